# The VSL Lab image: the lab server, the rig emulator, and `vsl-lab api` / `vsl-lab worker` for
# the `scale` profile (services in docker-compose.yml).
# Browser libraries come from npm at build time (no CDN at run time).
FROM node:20-slim AS web
WORKDIR /web
COPY frontend_static/package.json frontend_static/package-lock.json ./
RUN npm ci --no-audit --no-fund

FROM python:3.11-slim
WORKDIR /app
ENV PYTHONUNBUFFERED=1 \
    VSL_LAB_ALEMBIC_DIR=/app/alembic \
    VSL_LAB_STATIC_DIR=/app/frontend_static \
    VSL_NUMBA_CACHE_DIR=/tmp/vsl-numba
COPY pyproject.toml README.md alembic.ini ./
COPY backend ./backend
COPY alembic ./alembic
COPY frontend_static ./frontend_static
COPY --from=web /web/node_modules ./frontend_static/node_modules
# PostgreSQL's client tools: `vsl-lab db backup`/`restore` run pg_dump/pg_restore
RUN apt-get update && apt-get install -y --no-install-recommends postgresql-client \
    && rm -rf /var/lib/apt/lists/*
RUN pip install --no-cache-dir . && useradd --create-home lab && mkdir /data /series \
    && chown lab /data /series
USER lab
EXPOSE 8000 8080 7700
# The rig link's shared secret is mounted at run time (docker-compose secret), never copied in.
CMD ["vsl-lab", "serve"]
