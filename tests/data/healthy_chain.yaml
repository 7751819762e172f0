# db becomes ready (creates its ready file) a little after it starts; api
# depends on db being healthy and records what it saw when it started.
name: chain
services:
  db:
    image: example/db:latest
    command: >-
      python -c "import pathlib, signal, time;
      print('db booting', flush=True); time.sleep(0.4);
      pathlib.Path('${AD_TEST_DIR:?set by the test}', 'db.ready').write_text('ok');
      print('db ready', flush=True); signal.pause()"
    healthcheck:
      test: ["CMD", "python", "-c", "import os, sys; sys.exit(0 if os.path.exists(os.path.join(os.environ['AD_TEST_DIR'], 'db.ready')) else 1)"]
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
