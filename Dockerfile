# One image for every steerlab service (backend, rig); the command picks the role.
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    STEERLAB_DATA_DIR=/data \
    NUMBA_CACHE_DIR=/tmp/numba-cache

WORKDIR /app
COPY pyproject.toml README.md requirements.lock ./
COPY controller ./controller
COPY backend ./backend
COPY frontend ./frontend
COPY protocols ./protocols
COPY data/roads ./data/roads
# Exactly the locked versions (with hashes), then steerlab itself without resolving again.
RUN pip install --no-cache-dir --require-hashes --no-deps -r requirements.lock \
    && pip install --no-cache-dir --no-deps --no-build-isolation . && mkdir -p /data

VOLUME ["/data"]
EXPOSE 8000 8080
ENTRYPOINT ["steerlab"]
CMD ["run"]
