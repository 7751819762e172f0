# 'parent' forks a grandchild that must not survive `ad down`.
name: longrun
services:
  parent:
    command: sh -c 'sleep 600 & echo $$! > "$$AD_TEST_DIR/grandchild.pid"; echo parent up; wait'
  worker:
    command: python -c "import time; print('worker up', flush=True); time.sleep(600)"
    depends_on: [parent]
    stop_signal: SIGINT
