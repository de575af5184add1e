"""ParaView output: particles as VTK XML unstructured grids (.vtu, vertices with point data)
collected in a .pvd time series. Binary (base64) inline data, no extra dependency."""

import base64
import os
import struct
from xml.sax.saxutils import quoteattr

import numpy as np

_VTK_TYPES = {
    np.dtype(np.float64): "Float64",
    np.dtype(np.float32): "Float32",
    np.dtype(np.int32): "Int32",
    np.dtype(np.int64): "Int64",
    np.dtype(np.uint8): "UInt8",
}


def data_array(name, arr, ncomp=None):
    arr = np.ascontiguousarray(arr)
    if arr.dtype not in _VTK_TYPES:
        arr = arr.astype(np.float64)
    raw = arr.tobytes()
    payload = base64.b64encode(struct.pack("<Q", len(raw)) + raw).decode("ascii")
    comps = f' NumberOfComponents="{ncomp}"' if ncomp else ""
    return (
        f'<DataArray type="{_VTK_TYPES[arr.dtype]}" Name={quoteattr(name)}{comps} format="binary">'
        f"{payload}</DataArray>\n"
    )


def write_points_vtu(path, points, point_data):
    """Write points (N, 3) with a dict of point arrays ((N,) or (N, k)) to a .vtu file."""
    points = np.asarray(points, dtype=np.float64)
    n = points.shape[0]
    parts = [
        '<?xml version="1.0"?>\n',
        '<VTKFile type="UnstructuredGrid" version="1.0" byte_order="LittleEndian" '
        'header_type="UInt64">\n',
        f'<UnstructuredGrid><Piece NumberOfPoints="{n}" NumberOfCells="{n}">\n',
        "<PointData>\n",
    ]
    for name, arr in point_data.items():
        arr = np.asarray(arr)
        parts.append(data_array(name, arr, arr.shape[1] if arr.ndim == 2 else None))
    parts += [
        "</PointData>\n",
        "<Points>\n",
        data_array("Points", points, 3),
        "</Points>\n",
        "<Cells>\n",
        data_array("connectivity", np.arange(n, dtype=np.int64)),
        data_array("offsets", np.arange(1, n + 1, dtype=np.int64)),
        data_array("types", np.ones(n, dtype=np.uint8)),  # VTK_VERTEX
        "</Cells>\n</Piece></UnstructuredGrid>\n</VTKFile>\n",
    ]
    with open(path, "w") as fh:
        fh.write("".join(parts))


class ParticleSeries:
    """Writes ``<stem>_<k>.vtu`` snapshots of a particle set and keeps ``<stem>.pvd`` up to date
    (rewritten after each snapshot, so an interrupted run still leaves a readable series)."""

    def __init__(self, folder, stem="particles"):
        self.folder = folder
        self.stem = stem
        self.entries = []
        os.makedirs(folder, exist_ok=True)

    def write(self, time, particles, extra=None):
        """Snapshot at ``time`` (s): radius, velocity, spin, force, contact count, id (+
        ``extra``)."""
        p = particles
        name = f"{self.stem}_{len(self.entries):05d}.vtu"
        data = {
            "radius": p.r,
            "velocity": p.v,
            "spin": p.w,
            "force": p.f,
            "contacts": p.ncontact.astype(np.int32),
            "id": p.ids,
        }
        data.update(extra or {})
        write_points_vtu(os.path.join(self.folder, name), p.x, data)
        self.entries.append((float(time), name))
        with open(os.path.join(self.folder, f"{self.stem}.pvd"), "w") as fh:
            fh.write(
                '<?xml version="1.0"?>\n<VTKFile type="Collection" version="0.1">\n<Collection>\n'
            )
            for t, f in self.entries:
                fh.write(f'<DataSet timestep="{t:.9g}" part="0" file="{f}"/>\n')
            fh.write("</Collection>\n</VTKFile>\n")
