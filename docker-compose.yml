# HARP Mission Control with PostgreSQL. No Docker engine runs on the development machines: this file is kept
# correct by construction and checked by tests/test_deployment.py.
services:
  harp:
    build:
      context: .
      dockerfile: Dockerfile
    image: harp-mission-control:latest
    environment:
      HARP_DATABASE_URL: postgresql+psycopg://harp:harp@db:5432/harp
      HARP_DATA_DIR: /data
      HARP_HOST: 0.0.0.0
      HARP_PORT: "8000"
      HARP_WORKERS: "2"  # API worker processes sharing the database (backend/coordination.py)
    ports:
      - "8000:8000"
    volumes:
      - harp-data:/data
    depends_on:
      db:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "curl", "-fsS", "http://127.0.0.1:8000/api/v1/health"]
      interval: 10s
      timeout: 3s
      retries: 5
    restart: unless-stopped
  db:
    image: postgres:16
    environment:
      POSTGRES_USER: harp
      POSTGRES_PASSWORD: harp
      POSTGRES_DB: harp
    volumes:
      - harp-db:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U harp -d harp"]
      interval: 5s
      timeout: 3s
      retries: 10
    restart: unless-stopped
volumes:
  harp-data:
  harp-db:
