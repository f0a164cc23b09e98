# The VSL Lab image: the lab server and the rig emulator (two services in docker-compose.yml).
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
RUN pip install --no-cache-dir . && useradd --create-home lab && mkdir /data && chown lab /data
USER lab
EXPOSE 8000 8080 7700
# The rig link's shared secret is mounted at run time (docker-compose secret), never copied in.
CMD ["vsl-lab", "serve"]
