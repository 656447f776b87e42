# One image for the API and the worker (docker-compose.yml runs it as both).
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1

WORKDIR /app
# the package, migrations/, alembic.ini, constraints.txt and frontend/ when present (see
# .dockerignore); the versions are the ones constraints.txt pins (`make lock`)
COPY . .
RUN pip install -c constraints.txt -e . \
    && useradd --create-home --uid 1000 dpflex \
    && mkdir -p /app/data \
    && chown dpflex:dpflex /app/data

USER dpflex
# Listens on all interfaces, so `dpflex serve` refuses to start unless DPFLEX_SECRET_KEY
# (32+ characters) is given at run time (docker run -e DPFLEX_SECRET_KEY=...); no secret
# is ever baked into the image.
ENV DPFLEX_HOST=0.0.0.0 \
    DPFLEX_PORT=8000 \
    DPFLEX_DATABASE_URL=sqlite:////app/data/dpflex.sqlite3 \
    DPFLEX_HUEY_SQLITE_PATH=/app/data/huey.sqlite3
VOLUME ["/app/data"]
EXPOSE 8000

HEALTHCHECK --interval=10s --timeout=5s --start-period=30s --retries=5 \
    CMD ["python", "-c", "import sys, urllib.request; sys.exit(urllib.request.urlopen('http://127.0.0.1:8000/api/health', timeout=4).status != 200)"]

# API with an embedded worker; docker-compose.yml runs `serve --no-worker` and `worker`.
CMD ["sh", "-c", "dpflex migrate && exec dpflex serve"]
