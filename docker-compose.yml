# No Docker engine runs on the development machines: this file is kept correct by construction and checked by
# tests/test_deployment.py.
services:
  harp:
    build:
      context: .
      dockerfile: Dockerfile
    image: harp-mission-control:latest
    volumes:
      - harp-data:/data
volumes:
  harp-data:
