# VSL Lab: the lab server bridged to a rig emulator. `docker compose up`, then
# http://127.0.0.1:8000/docs (API), http://127.0.0.1:8080 (3D view). Ports bind to localhost.
services:
  rig:
    build: .
    command: ["vsl-lab", "rig-emulator", "--host", "0.0.0.0", "--port", "7700", "--speed", "1"]
    ports:
      - "127.0.0.1:7700:7700"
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
      VSL_LAB_HOST: "0.0.0.0"
      VSL_LAB_PORT: "8000"
      VSL_LAB_VIEWER_HOST: "0.0.0.0"
      VSL_LAB_VIEWER_PORT: "8080"
      VSL_LAB_DATABASE_URL: "sqlite:////data/vsl_lab.sqlite3"
      VSL_LAB_HIC_MAX: "0.01"
    ports:
      - "127.0.0.1:8000:8000"
      - "127.0.0.1:8080:8080"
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

volumes:
  lab-data: {}
