# Production-like setup on one host: PostgreSQL, the ground station and one simulated drone.
#   docker compose up --build        then open http://localhost:8000
services:
  postgres:
    image: postgres:16
    environment:
      POSTGRES_USER: searchlight
      POSTGRES_PASSWORD: searchlight
      POSTGRES_DB: searchlight
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U searchlight -d searchlight"]
      interval: 2s
      timeout: 3s
      retries: 30

  gcs:
    build: .
    command: ["gcs", "--host", "0.0.0.0", "--port", "8000", "--data-dir", "/data", "--mavlink", "udpin:0.0.0.0:14550"]
    environment:
      SEARCHLIGHT_DATABASE_URL: postgresql+psycopg://searchlight:searchlight@postgres:5432/searchlight
    ports:
      - "8000:8000"
      - "14550:14550/udp"
    volumes:
      - gcsdata:/data
    depends_on:
      postgres:
        condition: service_healthy

  sim-agent:
    build: .
    command: ["agent", "--sim", "--mavlink", "udpout:gcs:14550", "--gcs", "http://gcs:8000"]
    depends_on:
      - gcs

volumes:
  pgdata:
  gcsdata:
