# The service runs, but its healthcheck never passes.
name: unhealthy
services:
  sensor:
    command: >-
      python -c "import time; print('sensor: calibration file missing', flush=True); time.sleep(600)"
    healthcheck:
      test: ["CMD-SHELL", "echo probe says no; exit 1"]
      interval: 50ms
      retries: 2
  planner:
    command: python -c "import time; time.sleep(600)"
    depends_on:
      sensor:
        condition: service_healthy
