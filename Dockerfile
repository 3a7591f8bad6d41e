# The HISAR teleoperation demo server.
#   docker build -t hisar-demo .
#   docker run --rm -p 127.0.0.1:8080:8080 hisar-demo     # then open http://localhost:8080
# Inside the container the server must listen on 0.0.0.0 to be reachable through the published
# port; publish it on 127.0.0.1 (as above) unless you mean to expose the robot to your network.
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1

# Mesa's EGL and llvmpipe: the scope monitor's image is rendered here with OpenGL, no GPU needed.
RUN apt-get update \
    && apt-get install -y --no-install-recommends libegl1 libgl1-mesa-dri \
    && rm -rf /var/lib/apt/lists/*

RUN useradd --create-home --uid 1000 hisar
WORKDIR /opt/hisar

# Dependencies first, so that code changes do not re-download them.
COPY pyproject.toml README.md ./
RUN python -c "import tomllib; deps = tomllib.load(open('pyproject.toml', 'rb'))['project']['dependencies']; open('/tmp/requirements.txt', 'w').write('\n'.join(deps))" \
    && pip install -r /tmp/requirements.txt

COPY hisar ./hisar
COPY app ./app
COPY assets ./assets
# The control cycle's numba kernels (hisar.jit) compile on first use and are cached here: the cycle
# exercised once at build time (hisar.calibration), so that the server starts without compiling.
ENV NUMBA_CACHE_DIR=/opt/hisar/numba-cache
RUN pip install --no-deps . && python -c "import app.server; from hisar.calibration import exercise; exercise()" \
    && chown -R hisar "$NUMBA_CACHE_DIR"

RUN mkdir -p /opt/hisar/recordings && chown hisar /opt/hisar/recordings  # the Record button writes here
USER hisar
EXPOSE 8080
HEALTHCHECK --interval=30s --timeout=5s --start-period=20s \
    CMD python -c "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8080/', timeout=4)"
CMD ["hisar-demo", "--host", "0.0.0.0", "--port", "8080"]
