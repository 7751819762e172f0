# db becomes ready (creates its ready file) only after its healthcheck has failed once: it
# waits on a FIFO that a probe finding it not ready writes to. api depends on db being healthy
# and records what it saw when it started.
name: chain
services:
  db:
    image: example/db:latest
    command: >-
      python -c "import os, pathlib, signal;
      work = pathlib.Path('${AD_TEST_DIR:?set by the test}'); fifo = work / 'db.probed';
      os.mkfifo(fifo); print('db booting', flush=True);
      open(fifo).read(1); print('db ready', flush=True);
      (work / 'db.ready').write_text('ok'); signal.pause()"
    healthcheck:
      test:
        - CMD
        - python
        - -c
        - |
          import os, sys
          work = os.environ["AD_TEST_DIR"]
          if os.path.exists(os.path.join(work, "db.ready")):
              sys.exit(0)
          try:  # db is waiting on its FIFO: tell it a probe has failed
              fd = os.open(os.path.join(work, "db.probed"), os.O_WRONLY | os.O_NONBLOCK)
              os.write(fd, b"x")
              os.close(fd)
          except OSError:
              pass  # not booting yet
          sys.exit(1)
      interval: 100ms
      timeout: 5s
      retries: 100
    stop_grace_period: 5s
  api:
    build: ./api
    command:
      - python
      - -c
      - |
        import json, os, pathlib, signal
        work = pathlib.Path(os.environ["AD_TEST_DIR"])
        seen = {
            "db_ready_at_start": (work / "db.ready").exists(),
            "GREETING": os.environ.get("GREETING"),
            "MODE": os.environ.get("MODE"),
            "LITERAL": os.environ.get("LITERAL"),
            "FROM_LIST": os.environ.get("FROM_LIST"),
            "COUNT": os.environ.get("COUNT"),
        }
        (work / "api.json").write_text(json.dumps(seen))
        print("api serving", flush=True)
        signal.pause()
    environment:
      GREETING: ${GREETING:-hello}
      MODE: ${AD_TEST_MODE-default-mode}
      LITERAL: "costs $$5"
      COUNT: 3
    depends_on:
      db:
        condition: service_healthy
    restart: "no"
