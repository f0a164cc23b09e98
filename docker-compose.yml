# VSL Lab: the lab server bridged to a rig emulator. Before the first `docker compose up`, make
# the rig link's shared secret (never committed, never in the image):
#   mkdir -p secrets && python3 -c "import secrets; print(secrets.token_hex(32))" > secrets/rig_secret
# Then http://127.0.0.1:8000/docs (API), http://127.0.0.1:8080 (3D view). Those two ports bind
# to localhost; the rig port is not published at all: only the lab reaches it, on the internal
# network `rig-link`.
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

networks:
  default: {}
  rig-link:
    internal: true  # no route out, no published ports: the rig link only

secrets:
  rig_secret:
    file: ./secrets/rig_secret

volumes:
  lab-data: {}
