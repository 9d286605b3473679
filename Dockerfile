# HARP Mission Control server image: the package, the Debian libraries open3d needs, `harp serve`.
FROM python:3.11-slim
RUN apt-get update \
 && apt-get install -y --no-install-recommends libusb-1.0-0 libgomp1 curl \
 && rm -rf /var/lib/apt/lists/*
WORKDIR /app
COPY pyproject.toml README.md requirements.lock ./
COPY planner ./planner
COPY fleet ./fleet
COPY storage ./storage
COPY backend ./backend
COPY frontend_static ./frontend_static
# the runtime dependencies at the versions the tests passed with (requirements.lock holds dev tools too)
RUN pip install --no-cache-dir -c requirements.lock .
ENV HARP_DATA_DIR=/data \
    HARP_HOST=0.0.0.0 \
    HARP_PORT=8000
VOLUME ["/data"]
EXPOSE 8000
HEALTHCHECK --interval=10s --timeout=3s --retries=5 CMD curl -fsS http://127.0.0.1:8000/api/v1/health || exit 1
CMD ["harp", "serve"]
