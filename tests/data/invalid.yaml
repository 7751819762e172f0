# Invalid per the Compose specification: a misspelt key and an unknown condition.
services:
  api:
    comand: python -m api
    depends_on:
      db:
        condition: service_ready
  db:
    command: python -m db
