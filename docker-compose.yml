# dpflex: the API and a worker from one image, sharing a data volume.
#
#   docker compose up --build                              # SQLite + SqliteHuey on the volume
#   docker compose up --build --scale worker=3             # more workers, same host
#   DPFLEX_DATABASE_URL=postgresql://dpflex:dpflex@postgres:5432/dpflex \
#   DPFLEX_REDIS_URL=redis://redis:6379/0 \
#   docker compose --profile postgres --profile redis up --build   # scale-out services
#
# The API runs the migrations before it serves; workers start once the API is healthy.
# DPFLEX_SECRET_KEY must be set (32+ random characters): the API listens on 0.0.0.0 and
# refuses to start without it, and so does compose. Create one with
#   export DPFLEX_SECRET_KEY="$(python3 -c 'import secrets; print(secrets.token_urlsafe(32))')"

name: dpflex

x-dpflex-environment: &dpflex-environment
  DPFLEX_SECRET_KEY: ${DPFLEX_SECRET_KEY:?set DPFLEX_SECRET_KEY to a random secret of at least 32 characters}
  DPFLEX_DATABASE_URL: ${DPFLEX_DATABASE_URL:-sqlite:////app/data/dpflex.sqlite3}
  DPFLEX_REDIS_URL: ${DPFLEX_REDIS_URL:-}
  DPFLEX_HUEY_SQLITE_PATH: /app/data/huey.sqlite3
  DPFLEX_UPLOAD_LIMIT_MB: ${DPFLEX_UPLOAD_LIMIT_MB:-20}
  DPFLEX_LEASE_S: ${DPFLEX_LEASE_S:-30}
  DPFLEX_MAX_ATTEMPTS: ${DPFLEX_MAX_ATTEMPTS:-3}

x-optional-services: &optional-services
  postgres:
    condition: service_healthy
    required: false
  redis:
    condition: service_healthy
    required: false

services:
  api:
    build:
      context: .
      dockerfile: Dockerfile
    image: dpflex:latest
    command: ["sh", "-c", "dpflex migrate && exec dpflex serve --no-worker --host 0.0.0.0 --port 8000"]
    environment:
      <<: *dpflex-environment
    ports:
      - "${DPFLEX_PUBLISH_PORT:-8000}:8000"
    volumes:
      - dpflex-data:/app/data
    depends_on: *optional-services
    healthcheck:
      test: ["CMD", "python", "-c", "import sys, urllib.request; sys.exit(urllib.request.urlopen('http://127.0.0.1:8000/api/health', timeout=4).status != 200)"]
      interval: 10s
      timeout: 5s
      retries: 5
      start_period: 30s
    restart: unless-stopped

  worker:
    image: dpflex:latest
    command: ["dpflex", "worker"]
    environment:
      <<: *dpflex-environment
      DPFLEX_WORKER_ALIVE_FILE: /tmp/dpflex-worker.alive
    volumes:
      - dpflex-data:/app/data
    depends_on:
      api:
        condition: service_healthy
      <<: *optional-services
    healthcheck:
      test: ["CMD", "python", "-c", "import os, sys, time; sys.exit(time.time() - os.path.getmtime('/tmp/dpflex-worker.alive') > 30)"]
      interval: 15s
      timeout: 5s
      retries: 3
      start_period: 30s
    # SIGTERM: the worker gives its run back to the queue before the next control step
    stop_signal: SIGTERM
    stop_grace_period: 30s
    restart: unless-stopped

  postgres:
    image: postgres:16
    profiles: ["postgres"]
    environment:
      POSTGRES_USER: dpflex
      POSTGRES_PASSWORD: dpflex
      POSTGRES_DB: dpflex
    volumes:
      - postgres-data:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U dpflex -d dpflex"]
      interval: 5s
      timeout: 5s
      retries: 10
    restart: unless-stopped

  redis:
    image: redis:7
    profiles: ["redis"]
    command: ["redis-server", "--appendonly", "yes"]
    volumes:
      - redis-data:/data
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 5s
      timeout: 5s
      retries: 10
    restart: unless-stopped

volumes:
  dpflex-data:
  postgres-data:
  redis-data:
