# The service runs, but its healthcheck never passes.
name: unhealthy
services:
  sensor:
    command: >-
      python -c "import signal; print('sensor: calibration file missing', flush=True); signal.pause()"
    healthcheck:
      test: ["CMD-SHELL", "echo probe says no; exit 1"]
      interval: 50ms
      retries: 2
  planner:
    command: python -c "import signal; signal.pause()"
    depends_on:
      sensor:
        condition: service_healthy
