# hadolint's configuration for the Dockerfile (tests/test_packaging.py runs it; every warning fails).
ignored:
  # Pinning Debian package versions: python:3.11-slim follows Debian stable, whose point releases
  # replace the exact versions, so a pinned build breaks with every security update; the packages
  # are the Mesa EGL libraries, whose API does not change within a release.
  - DL3008
  # Pinning pip versions: the one `pip install` is of this project itself ('.[sim,vision,web]'),
  # whose dependencies are bounded in pyproject.toml, as for any other install of it.
  - DL3013
