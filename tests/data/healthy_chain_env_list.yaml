# The list forms: environment as KEY=VALUE items, depends_on as a list.
services:
  worker:
    command: python -c "import os, pathlib; pathlib.Path(os.environ['AD_TEST_DIR'], 'worker.env').write_text(os.environ['FROM_LIST'] + '|' + os.environ['PASSED_THROUGH'])"
    environment:
      - FROM_LIST=${GREETING:-hello}-list
      - PASSED_THROUGH
  after:
    command: python -c "import signal; signal.pause()"
    depends_on:
      - worker
