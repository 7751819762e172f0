# One-shot jobs that others wait for with service_completed_successfully.
name: oneshot
services:
  migrate:
    command: sh -c 'echo migrated > "$$AD_TEST_DIR/migrated"'
  app:
    command: sh -c 'test -f "$$AD_TEST_DIR/migrated" && echo app-saw-migration > "$$AD_TEST_DIR/app.out"; sleep 600'
    depends_on:
      migrate:
        condition: service_completed_successfully
  broken_migrate:
    command: >-
      sh -c 'echo "migration 0042 failed: table locked"; exit 2'
  broken_app:
    command: sleep 600
    depends_on:
      broken_migrate:
        condition: service_completed_successfully
