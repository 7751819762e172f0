# Both services crash at once on every start; each may be restarted twice.
name: crashloop
services:
  crash_inline:
    command: sh -c 'echo started >> "$$AD_TEST_DIR/crash_inline.starts"; echo "crash_inline giving up"; exit 3'
    restart: on-failure:2
  crash_deploy:
    command: sh -c 'echo started >> "$$AD_TEST_DIR/crash_deploy.starts"; exit 4'
    restart: on-failure
    deploy:
      restart_policy:
        max_attempts: 2
        delay: 50ms
