# HARP Mission Control image: the package, its Debian run-time libraries, and the `harp` command.
FROM python:3.11-slim
RUN apt-get update \
 && apt-get install -y --no-install-recommends libusb-1.0-0 libgomp1 \
 && rm -rf /var/lib/apt/lists/*
WORKDIR /app
COPY pyproject.toml README.md ./
COPY planner ./planner
COPY fleet ./fleet
COPY storage ./storage
COPY backend ./backend
RUN pip install --no-cache-dir .
VOLUME ["/data"]
WORKDIR /data
# The main job until the server lands: a terrain map of the demo field course.
CMD ["sh", "-c", "harp demo-cloud /data/field_course.ply && harp map /data/field_course.ply -o /data/field_course.npz --json"]
