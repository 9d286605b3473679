"""What a point-cloud file claims about itself, checked against its size before any reader allocates.

open3d and laspy trust a file's header: an ASCII PCD of 13 kB that claims 10⁹ points makes open3d allocate
about 22 GB. These checks read the header alone (a few kB) and refuse a claim the file's bytes cannot hold,
or one above the point limit, with one clear message.
"""

from __future__ import annotations

import struct
from pathlib import Path

from planner.errors import CloudReadError, CloudTooLargeError

HEADER_BYTES = 64 * 1024
"""Longest header read: real PCD and PLY headers are a few hundred bytes."""
MIN_TEXT_BYTES_PER_VALUE = 2
"""A value of a text cloud takes at least one digit and one separator."""
PLY_SIZES = {
    "char": 1, "int8": 1, "uchar": 1, "uint8": 1, "short": 2, "int16": 2, "ushort": 2, "uint16": 2,
    "int": 4, "int32": 4, "uint": 4, "uint32": 4, "float": 4, "float32": 4, "double": 8, "float64": 8,
}  # fmt: skip


def check_cloud_file(path: Path, suffix: str, max_points: int | None) -> None:
    """Refuse ``path`` if its header claims more points than its bytes hold, or more than ``max_points``."""
    size = path.stat().st_size
    with path.open("rb") as fh:
        head = fh.read(HEADER_BYTES)
    if suffix == ".pcd":
        claimed = _pcd_claim(path.name, head, size)
    elif suffix == ".ply":
        claimed = _ply_claim(path.name, head, size)
    elif suffix == ".pts":
        claimed = _pts_claim(path.name, head, size)
    elif suffix in (".las", ".laz"):
        _check_las_layout(path.name, head, size)  # the point count is checked on laspy's parsed header
        return
    else:
        return
    check_point_limit(path.name, claimed, max_points)


def check_point_limit(name: str, claimed: int, max_points: int | None) -> None:
    if max_points is not None and claimed > max_points:
        raise CloudTooLargeError(f"{name}: the cloud has {claimed:,} points; the limit is {max_points:,}")


LAS_VLR_HEADER_BYTES = 54
LAS_EVLR_HEADER_BYTES = 60


def _check_las_layout(name: str, head: bytes, size: int) -> None:
    """The records a LAS header announces must fit where it puts them: laspy reads as many variable-length
    records as the header counts, and a damaged count (671 million in a 378-byte file) kept it reading and
    allocating until the machine ran out of memory."""
    if len(head) < 107 or head[:4] != b"LASF":
        raise CloudReadError(f"{name}: not a readable LAS/LAZ file (no LASF signature)")
    minor = head[25]
    header_bytes, points_offset, vlrs = struct.unpack_from("<HII", head, 94)
    if not header_bytes <= points_offset <= size:
        raise CloudReadError(f"{name}: corrupt LAS header: point data at byte {points_offset:,} of {size:,}")
    if vlrs * LAS_VLR_HEADER_BYTES > points_offset - header_bytes:
        raise CloudReadError(
            f"{name}: corrupt LAS header: {vlrs:,} variable-length records cannot fit in its "
            f"{points_offset - header_bytes:,} bytes before the points"
        )
    if minor >= 4 and len(head) >= 247:
        evlr_start, evlrs = struct.unpack_from("<QI", head, 235)
        if evlrs and (evlr_start > size or evlrs * LAS_EVLR_HEADER_BYTES > size - evlr_start):
            raise CloudReadError(f"{name}: corrupt LAS header: {evlrs:,} extended records cannot fit in the file")


def check_las_claim(name: str, claimed: int, point_bytes: int, record_bytes: int, compressed: bool) -> None:
    """An uncompressed LAS must hold ``claimed`` records of ``record_bytes`` in its ``point_bytes`` of point
    data; a LAZ at least a bit per point in its compressed chunks (LAZ packs a real scan's point into 2 to 10
    bytes: 20 M identical points in 135 KB, padded to pass a check on the file's size, took 2 GB to read)."""
    room = max(point_bytes, 0)
    need = claimed // 8 if compressed else claimed * record_bytes
    if need > room:
        kind = "LAZ" if compressed else "LAS"
        raise CloudReadError(
            f"{name}: the {kind} header claims {claimed:,} points, more than its {room:,} bytes of point data hold"
        )


def check_laz_chunk_table(path: Path, points_offset: int, claimed: int, laszip_vlr: bytes) -> int:
    """The bytes of compressed points a LAZ file holds: the sum of its chunk table's chunk sizes (padding
    after the points, or around the table, holds none). The table must lie inside the file and count no more
    chunks than there are points (or bytes) before it is read: the decompressor sizes its table from that
    count, and a damaged one made it ask for 31 GB and abort the process."""
    import lazrs

    size = path.stat().st_size
    with path.open("rb") as f:
        f.seek(points_offset)
        (table_offset,) = _unpack(path.name, "<q", f.read(8))
        if table_offset == -1:  # written by a streaming writer: the offset is in the file's last 8 bytes
            f.seek(max(size - 8, 0))
            (table_offset,) = _unpack(path.name, "<q", f.read(8))
        if not points_offset + 8 <= table_offset <= size - 8:
            raise CloudReadError(f"{path.name}: corrupt LAZ file: its chunk table offset {table_offset:,} is outside")
        f.seek(table_offset)
        _version, chunks = _unpack(path.name, "<II", f.read(8))
        if chunks > min(claimed + 1, size):
            raise CloudReadError(
                f"{path.name}: corrupt LAZ file: its chunk table counts {chunks:,} chunks for {claimed:,} points"
            )
        f.seek(table_offset)
        try:
            table = lazrs.read_chunk_table_only(f, lazrs.LazVlr(laszip_vlr))
        except lazrs.LazrsError as exc:
            raise CloudReadError(f"{path.name}: corrupt LAZ file: its chunk table cannot be read ({exc})") from None
    return min(sum(int(entry[-1]) for entry in table), table_offset - points_offset - 8)


def _unpack(name: str, layout: str, data: bytes) -> tuple[int, ...]:
    try:
        return struct.unpack(layout, data)
    except struct.error:
        raise CloudReadError(f"{name}: truncated LAZ file (its chunk table is missing)") from None


def _lines(name: str, head: bytes, end_keyword: bytes, kind: str) -> tuple[list[list[str]], int]:
    """Header lines split into words, and the byte offset just past the line that starts with
    ``end_keyword``."""
    lines, offset = [], 0
    for raw in head.split(b"\n"):
        offset += len(raw) + 1
        words = raw.decode("ascii", errors="replace").split()
        if words:
            lines.append(words)
            if raw.lstrip().startswith(end_keyword):
                return lines, offset
    raise CloudReadError(
        f"{name}: no points could be read (corrupt or truncated {kind} file: no {end_keyword.decode()} line "
        f"in the first {HEADER_BYTES // 1024} kB)"
    )


def _integer(name: str, text: str, what: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise CloudReadError(f"{name}: {what} is not a whole number ({text!r})") from None
    if value < 0:
        raise CloudReadError(f"{name}: {what} is negative ({value})")
    return value


def _pcd_claim(name: str, head: bytes, size: int) -> int:
    lines, data_offset = _lines(name, head, b"DATA", "PCD")
    fields = {words[0].upper(): words[1:] for words in lines if not words[0].startswith("#")}
    if "POINTS" in fields:
        points = _integer(name, fields["POINTS"][0], "POINTS")
    else:
        points = _integer(name, fields.get("WIDTH", ["0"])[0], "WIDTH") * _integer(
            name, fields.get("HEIGHT", ["1"])[0], "HEIGHT"
        )
    sizes = [_integer(name, s, "SIZE") for s in fields.get("SIZE", [])]
    counts = [_integer(name, c, "COUNT") for c in fields.get("COUNT", ["1"] * len(sizes))]
    if len(counts) != len(sizes):
        raise CloudReadError(f"{name}: the PCD header's SIZE and COUNT disagree")
    point_bytes = sum(s * c for s, c in zip(sizes, counts, strict=True))
    values = sum(counts) or 3
    data = fields["DATA"][0].lower() if fields.get("DATA") else ""
    room = size - data_offset
    if data == "binary":
        need = points * point_bytes
    elif data == "binary_compressed":
        block = head[data_offset : data_offset + 8]  # compressed and uncompressed sizes, in the head we read
        if len(block) < 8:
            raise CloudReadError(f"{name}: truncated: no compressed block after the header")
        compressed, uncompressed = struct.unpack("<II", block)
        if uncompressed != points * point_bytes:
            raise CloudReadError(
                f"{name}: the PCD header claims {points:,} points ({points * point_bytes:,} bytes), its compressed "
                f"block unpacks to {uncompressed:,} bytes"
            )
        need = compressed + 8
    else:
        need = points * values * MIN_TEXT_BYTES_PER_VALUE - 1
    if need > room:
        raise CloudReadError(
            f"{name}: the PCD header claims {points:,} points, more than its {max(room, 0):,} bytes of data hold"
        )
    return points


def _ply_claim(name: str, head: bytes, size: int) -> int:
    """The vertex count a PLY header claims, checked against the bytes after it: in a binary file every
    element's rows take at least their scalar properties' bytes (a list at least its count's), whatever the
    elements' order (a ``face 0`` declared before the vertices must not hide them)."""
    lines, data_offset = _lines(name, head, b"end_header", "PLY")
    fmt = next((words[1] for words in lines if words[0] == "format" and len(words) > 1), "")
    vertices, values, in_vertex = 0, 0, False
    rows: list[list[int]] = []  # per element: its count, then the least bytes of one of its rows
    for words in lines:
        if words[0] == "element" and len(words) >= 3:
            in_vertex = words[1] == "vertex"
            rows.append([_integer(name, words[2], f"the {words[1]} count"), 0])
            if in_vertex:
                vertices = rows[-1][0]
        elif words[0] == "property" and rows and len(words) >= 3:
            if words[1] == "list":
                if in_vertex:
                    raise CloudReadError(f"{name}: a PLY vertex with list properties is not a point cloud")
                rows[-1][1] += PLY_SIZES.get(words[2], 1)  # the list's count; its items may be none
                continue
            if words[1] not in PLY_SIZES:
                raise CloudReadError(f"{name}: unknown PLY property type {words[1]!r}")
            rows[-1][1] += PLY_SIZES[words[1]]
            values += in_vertex
    room = size - data_offset
    if fmt.startswith("binary"):
        need = sum(count * row_bytes for count, row_bytes in rows)
    else:
        need = vertices * max(values, 3) * MIN_TEXT_BYTES_PER_VALUE - 1 if fmt == "ascii" else 0
    if need > room:
        raise CloudReadError(
            f"{name}: the PLY header claims {vertices:,} vertices, more than its {max(room, 0):,} bytes of data hold"
        )
    return vertices


def _pts_claim(name: str, head: bytes, size: int) -> int:
    """A ``.pts`` file may open with its point count on a line of its own; open3d allocates by it."""
    first = head.split(b"\n", 1)[0].split()
    if len(first) != 1:
        return size // (3 * MIN_TEXT_BYTES_PER_VALUE)
    claimed = _integer(name, first[0].decode("ascii", errors="replace"), "the point count")
    if claimed * 3 * MIN_TEXT_BYTES_PER_VALUE > size:
        raise CloudReadError(f"{name}: the first line claims {claimed:,} points, more than its {size:,} bytes hold")
    return claimed
