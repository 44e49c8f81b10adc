# C2R3D at scale on one host: Redis broker, PostgreSQL job store, the API, a GPU worker and the
# webhook pool (its own queue and processes, so a slow receiver never holds a GPU slot), with the
# artifact store on a shared volume. More workers: `docker compose up --scale worker=4` (one per
# GPU; give each its own device_ids). Needs the NVIDIA container toolkit for the worker.
name: c2r3d

x-c2r3d-env: &c2r3d-env
  C2R3D_DATABASE_URL: postgresql+psycopg2://c2r3d:c2r3d@postgres:5432/c2r3d
  C2R3D_BROKER_URL: redis://redis:6379/0
  C2R3D_DATA_DIR: /data
  C2R3D_API_KEYS_REQUIRED: "true"
  # no default: compose refuses to start without one (openssl rand -hex 32 > .env as
  # C2R3D_WEBHOOK_SECRET=...), so that no receiver trusts a signature made with a public key
  C2R3D_WEBHOOK_SECRET: ${C2R3D_WEBHOOK_SECRET:?set C2R3D_WEBHOOK_SECRET (e.g. in .env) to sign webhooks}

services:
  redis:
    image: redis:7-alpine
    command: ["redis-server", "--appendonly", "yes"]
    volumes: ["redis-data:/data"]
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 5s
      retries: 10

  postgres:
    image: postgres:16-alpine
    environment:
      POSTGRES_USER: c2r3d
      POSTGRES_PASSWORD: c2r3d
      POSTGRES_DB: c2r3d
    volumes: ["postgres-data:/var/lib/postgresql/data"]
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U c2r3d"]
      interval: 5s
      retries: 10

  api:
    build:
      context: .
      dockerfile: docker/Dockerfile.api
    environment: *c2r3d-env
    ports: ["8000:8000"]
    volumes: ["artifacts:/data"]
    depends_on:
      redis: {condition: service_healthy}
      postgres: {condition: service_healthy}
    restart: unless-stopped

  worker:
    build:
      context: .
      dockerfile: docker/Dockerfile.worker
    command: ["python", "-m", "worker", "reconstruct"]
    environment:
      <<: *c2r3d-env
      C2R3D_DEVICE: cuda
    volumes: ["artifacts:/data"]
    depends_on:
      redis: {condition: service_healthy}
      postgres: {condition: service_healthy}
    restart: unless-stopped
    deploy:
      resources:
        reservations:
          devices:
            - driver: nvidia
              count: 1
              capabilities: [gpu]

  webhooks:
    # the API's image: delivering a webhook needs neither a GPU nor torch
    build:
      context: .
      dockerfile: docker/Dockerfile.api
    command: ["python", "-m", "worker", "webhooks"]
    environment: *c2r3d-env
    depends_on:
      redis: {condition: service_healthy}
      postgres: {condition: service_healthy}
    restart: unless-stopped
    healthcheck:
      test: ["CMD", "python", "-m", "worker.health", "webhooks"]
      interval: 30s
      timeout: 15s
      start_period: 60s
      retries: 3

volumes:
  redis-data:
  postgres-data:
  artifacts:
