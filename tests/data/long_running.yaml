# 'parent' forks a grandchild that must not survive `ad down`.
name: longrun
services:
  parent:
    command: sh -c 'sleep 600 & echo $$! > "$$AD_TEST_DIR/grandchild.pid"; echo parent up; wait'
  worker:
    command: python -c "import signal; print('worker up', flush=True); signal.pause()"
    depends_on: [parent]
    stop_signal: SIGINT
