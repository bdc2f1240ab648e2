"""Reader of VTK XML PolyData files (``.vtp``).

DataArrays in ``ascii``, inline ``binary`` (base64, with a UInt32 or UInt64 header per
``header_type``) and ``appended`` (raw or base64) format; uncompressed or compressed with
``vtkZLibDataCompressor`` (the blocked layout: ``[nblocks, block size, last block size,
compressed sizes...]``). Polys (any polygon, fan triangulated) and Strips become triangles;
Verts and Lines are ignored; several Pieces are concatenated.
"""

from __future__ import annotations

import base64
import binascii
import re
import xml.etree.ElementTree as ET
import zlib
from pathlib import Path

import numpy as np

from musdisc.errors import MalformedFileError
from musdisc.io.mesh.vtk_legacy import polygons_to_triangles, strips_to_triangles
from musdisc.io.paths import read_bytes

_TYPES = {
    "Int8": "i1",
    "UInt8": "u1",
    "Int16": "i2",
    "UInt16": "u2",
    "Int32": "i4",
    "UInt32": "u4",
    "Int64": "i8",
    "UInt64": "u8",
    "Float32": "f4",
    "Float64": "f8",
}


def _b64_chars(nbytes: int) -> int:
    return 4 * ((nbytes + 2) // 3)


class _Decoder:
    """Decodes the DataArrays of one file (knows byte order, header type, compressor)."""

    def __init__(self, path: Path, root: ET.Element, appended: bytes | None, encoding: str):
        self.path = path
        order = root.get("byte_order", "LittleEndian")
        if order not in ("LittleEndian", "BigEndian"):
            raise self.fail(f"unknown byte_order {order!r}")
        self.order = "<" if order == "LittleEndian" else ">"
        htype = root.get("header_type", "UInt32")
        if htype not in ("UInt32", "UInt64"):
            raise self.fail(f"unsupported header_type {htype!r} (UInt32 or UInt64)")
        self.header = np.dtype(self.order + _TYPES[htype])
        comp = root.get("compressor", "")
        if comp not in ("", "vtkZLibDataCompressor"):
            raise self.fail(
                f"compressor {comp!r} is not supported; re-save the file uncompressed or with "
                "zlib compression"
            )
        self.compressed = comp == "vtkZLibDataCompressor"
        self.appended = appended
        self.encoding = encoding

    def fail(self, what: str) -> MalformedFileError:
        return MalformedFileError(f"{self.path}: {what}")

    # -- byte sources --------------------------------------------------------------------
    def _read_b64(self, text: bytes, start: int, nbytes: int) -> tuple[bytes, int]:
        end = start + _b64_chars(nbytes)
        if end > len(text):
            raise self.fail("base64 data is shorter than its header says (truncated?)")
        try:
            return base64.b64decode(text[start:end], validate=True)[:nbytes], end
        except binascii.Error as exc:
            raise self.fail(f"bad base64 data ({exc})") from None

    def _payload(self, raw: bytes, is_b64: bool) -> bytes:
        """Header + data (compressed or not) starting at raw[0] -> uncompressed data bytes."""
        hs = self.header.itemsize

        def header_items(n: int) -> tuple[np.ndarray, int]:
            if n < 0:
                raise self.fail(f"a data header declares {n} blocks")
            if is_b64:
                b, end = self._read_b64(raw, 0, n * hs)
            else:
                if n * hs > len(raw):
                    raise self.fail("appended data ends inside a header (truncated?)")
                b, end = raw[: n * hs], n * hs
            if len(b) < n * hs:
                raise self.fail("data header is shorter than it should be (truncated?)")
            items = np.frombuffer(b, dtype=self.header).astype(np.int64)
            if np.any(items < 0):  # a UInt64 beyond int64: no real file holds that many bytes
                raise self.fail(f"data header holds an implausible size {int(items.min())}")
            return items, end

        def body(start: int, nbytes: int, hbytes: int) -> bytes:
            if not is_b64:
                if start + nbytes > len(raw):
                    raise self.fail("appended data ends inside an array (truncated?)")
                return raw[start : start + nbytes]
            # VTK encodes the header and the data as two base64 streams; some writers use one.
            if hbytes % 3 and raw[start - 1 : start] != b"=":
                whole, _ = self._read_b64(raw, 0, hbytes + nbytes)
                return whole[hbytes:]
            out, _ = self._read_b64(raw, start, nbytes)
            return out

        if not self.compressed:
            (nbytes,), end = header_items(1)
            return body(end, int(nbytes), hs)
        (nblocks,), _ = header_items(1)
        head, end = header_items(3 + int(nblocks))
        block, last, sizes = int(head[1]), int(head[2]), head[3:]
        blob = body(end, int(sizes.sum()), (3 + int(nblocks)) * hs)
        parts, p = [], 0
        for s in sizes:
            try:
                parts.append(zlib.decompress(blob[p : p + int(s)]))
            except zlib.error as exc:
                raise self.fail(f"corrupt zlib block ({exc})") from None
            p += int(s)
        data = b"".join(parts)
        expected = block * (int(nblocks) - 1) + (last if last else block) if nblocks else 0
        if len(data) != expected:
            raise self.fail(f"decompressed {len(data)} bytes, header says {expected}")
        return data

    def _values(self, data: bytes, dtype: np.dtype, what: str) -> np.ndarray:
        if len(data) % dtype.itemsize:
            raise self.fail(
                f"{what}: {len(data)} bytes of data are not a whole number of {dtype.itemsize}-byte values"
            )
        return np.frombuffer(data, dtype=dtype)

    def array(self, da: ET.Element, ncomp: int, what: str) -> np.ndarray:
        """One DataArray -> (n, ncomp) or (n,) array of its native type."""
        tname = da.get("type", "")
        if tname not in _TYPES:
            raise self.fail(f"{what}: unsupported DataArray type {tname!r}")
        dtype = np.dtype(self.order + _TYPES[tname])
        fmt = da.get("format", "ascii")
        if fmt == "ascii":
            try:
                values = np.array((da.text or "").split()).astype(np.float64)
            except ValueError as exc:
                raise self.fail(f"{what}: a value is not a number ({exc})") from None
            out = values.astype(dtype.newbyteorder("="))
        elif fmt == "binary":
            text = re.sub(rb"\s+", b"", (da.text or "").encode("ascii", "replace"))
            out = self._values(self._payload(text, True), dtype, what)
        elif fmt == "appended":
            if self.appended is None:
                raise self.fail(f"{what}: format='appended' but there is no AppendedData")
            try:
                offset = int(da.get("offset", ""))
            except ValueError:
                raise self.fail(f"{what}: appended DataArray without a valid offset") from None
            raw = self.appended[offset:]
            out = self._values(self._payload(raw, self.encoding == "base64"), dtype, what)
        else:
            raise self.fail(f"{what}: unknown DataArray format {fmt!r}")
        if ncomp > 1:
            if out.size % ncomp:
                raise self.fail(f"{what}: {out.size} values are not a multiple of {ncomp}")
            out = out.reshape(-1, ncomp)
        return out


def _split_appended(data: bytes, path: Path) -> tuple[bytes, bytes | None, str]:
    """Cut the (possibly raw binary) AppendedData section out so that the rest parses as XML."""
    start = data.find(b"<AppendedData")
    if start < 0:
        return data, None, ""
    tag_end = data.find(b">", start)
    close = data.rfind(b"</AppendedData>")
    underscore = data.find(b"_", tag_end)
    if tag_end < 0 or close < 0 or underscore < 0 or underscore > close:
        raise MalformedFileError(f"{path}: cannot find the data of the AppendedData section")
    m = re.search(rb'encoding\s*=\s*"([^"]*)"', data[start:tag_end])
    encoding = m.group(1).decode("utf-8", "replace") if m else "raw"
    appended = data[underscore + 1 : close]
    if encoding == "base64":
        appended = re.sub(rb"\s+", b"", appended)
    elif encoding != "raw":
        raise MalformedFileError(f"{path}: unknown AppendedData encoding {encoding!r}")
    xml = data[:start] + data[close + len(b"</AppendedData>") :]
    return xml, appended, encoding


def _cells(dec: _Decoder, piece: ET.Element, tag: str, where: str) -> tuple[np.ndarray, ...]:
    sec = piece.find(tag)
    if sec is None:
        return ()
    arrays = {da.get("Name"): da for da in sec.findall("DataArray")}
    if "connectivity" not in arrays or "offsets" not in arrays:
        if not arrays:
            return ()
        raise dec.fail(f"{where} <{tag}> needs DataArrays 'connectivity' and 'offsets'")
    conn = dec.array(arrays["connectivity"], 1, f"{where} {tag} connectivity").astype(np.int64)
    ends = dec.array(arrays["offsets"], 1, f"{where} {tag} offsets").astype(np.int64)
    offsets = np.concatenate([[0], ends])
    if np.any(np.diff(offsets) < 0) or offsets[-1] != len(conn):
        raise dec.fail(f"{where} <{tag}>: offsets do not match the connectivity")
    return offsets, conn


def read_vtp(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Read a VTK XML PolyData file.

    Returns vertices : (n, 3) float64 in the file's units, and faces : (m, 3) int64 triangles.
    Raises :class:`MalformedFileError` naming the file (and the XML line for parse errors).
    """
    path = Path(path)
    xml, appended, encoding = _split_appended(read_bytes(path, "mesh file"), path)
    try:
        root = ET.fromstring(xml)
    except ET.ParseError as exc:
        line, col = exc.position
        raise MalformedFileError(
            f"{path}: line {line}, column {col}: not well-formed XML ({exc}); is this a VTK "
            "XML PolyData (.vtp) file?"
        ) from None
    except (LookupError, ValueError) as exc:  # the XML declaration names an unknown or multi-byte encoding
        raise MalformedFileError(
            f"{path}: the XML declaration's encoding cannot be read ({exc}); save the file as UTF-8"
        ) from None
    if root.tag != "VTKFile" or root.get("type") != "PolyData":
        raise MalformedFileError(
            f"{path}: root element is <{root.tag} type={root.get('type')!r}>, expected "
            '<VTKFile type="PolyData">'
        )
    dec = _Decoder(path, root, appended, encoding)
    pieces = root.findall("PolyData/Piece")
    if not pieces:
        raise dec.fail("no <PolyData><Piece> element")
    all_pts, all_tris, base = [], [], 0
    for k, piece in enumerate(pieces):
        where = f"Piece {k}"
        text = piece.get("NumberOfPoints", "0")
        try:
            n = int(text)
        except ValueError:
            raise dec.fail(f"{where}: NumberOfPoints={text!r} is not a whole number") from None
        if n < 0:
            raise dec.fail(f"{where}: NumberOfPoints={n} is negative")
        da = piece.find("Points/DataArray")
        if da is None:
            if n:
                raise dec.fail(f"{where}: NumberOfPoints={n} but no <Points><DataArray>")
            continue
        pts = dec.array(da, 3, f"{where} Points").astype(np.float64)
        if pts.shape != (n, 3):
            raise dec.fail(f"{where}: {pts.shape[0]} points read, NumberOfPoints says {n}")
        for tag, fn in (("Polys", polygons_to_triangles), ("Strips", strips_to_triangles)):
            cells = _cells(dec, piece, tag, where)
            if cells:
                tris = fn(*cells)
                if len(tris) and (tris.min() < 0 or tris.max() >= n):
                    raise dec.fail(f"{where} <{tag}>: a cell refers to a point out of range")
                all_tris.append(tris + base)
        all_pts.append(pts)
        base += n
    vertices = np.concatenate(all_pts) if all_pts else np.zeros((0, 3))
    faces = np.concatenate(all_tris) if all_tris else np.zeros((0, 3), dtype=np.int64)
    return vertices, faces.astype(np.int64)
