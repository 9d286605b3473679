"""An XYZ tile server on loopback for the basemap tests and the browser walk (no tile comes from the
internet): red tiles in the east half of the world, green in the south half."""

from __future__ import annotations

import http.server
import io
import threading

from PIL import Image

from backend.viewer.basemap import TILE_PX


def _png(rgb: tuple[int, int, int]) -> bytes:
    out = io.BytesIO()
    Image.new("RGB", (TILE_PX, TILE_PX), rgb).save(out, "PNG")
    return out.getvalue()


class TileServer:
    """XYZ tiles on loopback: red in the east half of the world, green in the south half (so a tile's colour
    says which side of null island it lies on); ``mode`` makes it fail."""

    def __init__(self) -> None:
        self.requests: list[tuple[str, str]] = []
        self.mode = "ok"
        outer = self

        class Handler(http.server.BaseHTTPRequestHandler):
            def do_GET(self) -> None:
                outer.requests.append((self.path, self.headers.get("User-Agent", "")))
                z, x, y = (int(v) for v in self.path.strip("/").removesuffix(".png").split("/"))
                half = 2 ** (z - 1)
                body = {"ok": _png((255 * (x >= half), 255 * (y >= half), 0)), "junk": b"<html>no</html>"}.get(
                    outer.mode, b""
                )
                self.send_response(404 if outer.mode == "missing" else 200)
                self.send_header("Content-Length", str(len(body)))
                self.end_headers()
                self.wfile.write(body)

            def log_message(self, *args: object) -> None:
                pass

        self.httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}/{{z}}/{{x}}/{{y}}.png"
        threading.Thread(target=self.httpd.serve_forever, daemon=True).start()

    def close(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()
