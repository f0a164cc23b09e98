# VSL Lab: the lab server bridged to a rig emulator. Before the first `docker compose up`, make
# the rig link's shared secret (never committed, never in the image):
#   mkdir -p secrets && python3 -c "import secrets; print(secrets.token_hex(32))" > secrets/rig_secret
# Then http://127.0.0.1:8000/docs (API), http://127.0.0.1:8080 (3D view). Those two ports bind
# to localhost; the rig port is not published at all: only the lab reaches it, on the internal
# network `rig-link`.
#
# Profile `scale`: PostgreSQL, the API (`vsl-lab api`, 2 processes) and simulated workers
# (`vsl-lab worker --rig sim`, 2 replicas) on one database, the run series on a shared volume.
# Make the database's password first, then start those services (not the SQLite `lab`):
#   mkdir -p secrets && python3 -c "import secrets; print(secrets.token_hex(24))" > secrets/pg_password
#   docker compose --profile scale up -d postgres api worker     # API on http://127.0.0.1:8001
#   docker compose --profile scale up -d --scale worker=4 worker # more workers
# Backups: docker compose exec api vsl-lab db backup /series/backups/lab.dump
#
# Profile `dask` (with `scale`): a Dask scheduler, Dask workers (2 replicas × 2 processes) and a
# lab worker `sweeper` that runs the simulated items of the queue on that cluster
# (VSL_LAB_COMPUTE), storing each result as it arrives:
#   docker compose --profile scale --profile dask up -d postgres api dask-scheduler dask-worker sweeper
services:
  rig:
    build: .
    command: ["vsl-lab", "rig-emulator", "--host", "0.0.0.0", "--port", "7700", "--speed", "1",
              "--secret-file", "/run/secrets/rig_secret"]
    expose:
      - "7700"
    networks: [rig-link]
    secrets: [rig_secret]
    healthcheck:
      test: ["CMD", "python", "-c",
             "import socket; socket.create_connection(('127.0.0.1', 7700), 2).close()"]
      interval: 30s
      timeout: 5s
      retries: 3
    restart: unless-stopped

  lab:
    build: .
    command: ["sh", "-c", "vsl-lab db upgrade && vsl-lab serve"]
    environment:
      VSL_LAB_RIG: "bridge://rig:7700"
      VSL_LAB_RIG_SECRET_FILE: "/run/secrets/rig_secret"
      VSL_LAB_HOST: "0.0.0.0"
      VSL_LAB_PORT: "8000"
      VSL_LAB_VIEWER_HOST: "0.0.0.0"
      VSL_LAB_VIEWER_PORT: "8080"
      VSL_LAB_DATABASE_URL: "sqlite:////data/vsl_lab.sqlite3"
      VSL_LAB_HIC_MAX: "0.01"
    ports:
      - "127.0.0.1:8000:8000"
      - "127.0.0.1:8080:8080"
    networks: [default, rig-link]
    secrets: [rig_secret]
    volumes:
      - lab-data:/data
    depends_on:
      rig:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "python", "-c",
             "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/api/v1/health', timeout=3)"]
      interval: 15s
      timeout: 5s
      retries: 3
    restart: unless-stopped

  postgres:
    profiles: [scale]
    image: postgres:15  # the major version of the image's pg_dump (Debian bookworm's client)
    environment:
      POSTGRES_USER: "lab"
      POSTGRES_DB: "vsl_lab"
      POSTGRES_PASSWORD_FILE: "/run/secrets/pg_password"
    expose:
      - "5432"
    networks: [db-link]
    secrets: [pg_password]
    volumes:
      - pg-data:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD", "pg_isready", "-U", "lab", "-d", "vsl_lab"]
      interval: 5s
      timeout: 5s
      retries: 10
    restart: unless-stopped

  api:
    profiles: [scale]
    build: .
    # libpq reads PGPASSWORD, so the password is in neither the URL nor the environment file
    command: ["sh", "-c", "export PGPASSWORD=\"$$(cat /run/secrets/pg_password)\" && vsl-lab db upgrade && exec vsl-lab api --processes 2"]
    environment:
      VSL_LAB_DATABASE_URL: "postgresql://lab@postgres:5432/vsl_lab"
      VSL_LAB_ARTIFACTS_URL: "/series"
      VSL_LAB_HOST: "0.0.0.0"
      VSL_LAB_PORT: "8000"
      VSL_LAB_HIC_MAX: "0.01"
    ports:
      - "127.0.0.1:8001:8000"
    networks: [default, db-link]
    secrets: [pg_password]
    volumes:
      - series:/series
    depends_on:
      postgres:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "python", "-c",
             "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/api/v1/health', timeout=3)"]
      interval: 15s
      timeout: 5s
      retries: 3
    restart: unless-stopped

  worker:
    profiles: [scale]
    build: .
    command: ["sh", "-c", "export PGPASSWORD=\"$$(cat /run/secrets/pg_password)\" && vsl-lab db upgrade && exec vsl-lab worker --rig sim"]
    environment:
      VSL_LAB_DATABASE_URL: "postgresql://lab@postgres:5432/vsl_lab"
      VSL_LAB_ARTIFACTS_URL: "/series"
      VSL_LAB_HIC_MAX: "0.01"
      VSL_LAB_WORKER_LEASE_S: "10"
    deploy:
      replicas: 2  # each with its own simulated rig; a bridged rig gets exactly one worker
    networks: [db-link]
    secrets: [pg_password]
    volumes:
      - series:/series
    depends_on:
      postgres:
        condition: service_healthy
    stop_grace_period: 30s  # a running item is stopped safely and marked aborted
    restart: unless-stopped

  dask-scheduler:
    profiles: [dask]
    build: .
    command: ["dask", "scheduler", "--host", "0.0.0.0", "--port", "8786", "--no-dashboard"]
    expose:
      - "8786"
    networks: [dask-link]
    restart: unless-stopped

  dask-worker:
    profiles: [dask]
    build: .
    command: ["dask", "worker", "tcp://dask-scheduler:8786", "--nworkers", "2", "--nthreads", "1",
              "--no-dashboard"]
    deploy:
      replicas: 2
    networks: [dask-link]
    depends_on: [dask-scheduler]
    restart: unless-stopped

  sweeper:
    profiles: [dask]
    build: .
    command: ["sh", "-c", "export PGPASSWORD=\"$$(cat /run/secrets/pg_password)\" && vsl-lab db upgrade && exec vsl-lab worker --rig sim"]
    environment:
      VSL_LAB_DATABASE_URL: "postgresql://lab@postgres:5432/vsl_lab"
      VSL_LAB_ARTIFACTS_URL: "/series"
      VSL_LAB_COMPUTE: "dask://dask-scheduler:8786"
      VSL_LAB_HIC_MAX: "0.01"
    networks: [db-link, dask-link]
    secrets: [pg_password]
    volumes:
      - series:/series
    depends_on:
      postgres:
        condition: service_healthy
      dask-scheduler:
        condition: service_started
    stop_grace_period: 30s
    restart: unless-stopped

networks:
  default: {}
  rig-link:
    internal: true  # no route out, no published ports: the rig link only
  db-link:
    internal: true  # PostgreSQL is reached by the API and the workers only
  dask-link:
    internal: true  # the Dask scheduler and workers, reached by the sweeper only

secrets:
  rig_secret:
    file: ./secrets/rig_secret
  pg_password:
    file: ./secrets/pg_password

volumes:
  lab-data: {}
  pg-data: {}
  series: {}
