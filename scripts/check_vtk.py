#!/usr/bin/env python3
"""Read `geowind export vtk` output back with VTK's own XML readers (what ParaView uses).

The Rust tests parse the files with a generic XML parser and decode the appended block by hand;
this checks the other side: that VTK itself accepts the files and sees the same numbers.

    python3 -m venv /tmp/vtkenv && /tmp/vtkenv/bin/pip install vtk numpy
    /tmp/vtkenv/bin/python scripts/check_vtk.py [path/to/geowind]
"""

import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import vtk
from vtk.util.numpy_support import vtk_to_numpy as v2n

GEOWIND = sys.argv[1] if len(sys.argv) > 1 else "target/debug/geowind"


def run(*args):
    subprocess.run([GEOWIND, *map(str, args)], check=True, capture_output=True)


def read(reader, path):
    r = reader()
    r.SetFileName(str(path))
    r.Update()
    return r.GetOutput()


def main():
    d = Path(tempfile.mkdtemp())
    nz, ny, nx = 3, 4, 5
    w = np.random.default_rng(0).normal(size=(nz, ny, nx, 3)).astype(np.float32)
    w[2, 3, 4] = np.nan
    np.save(d / "w.npy", w)
    (d / "w.json").write_text(json.dumps({"dx": 2, "dy": 3, "dz": 1.5, "origin": [10, 20, 5]}))
    run("export", "vtk", "--wind", d / "w.npy", "--out", d / "w.vti")
    im = read(vtk.vtkXMLImageDataReader, d / "w.vti")
    assert im.GetDimensions() == (nx, ny, nz)
    assert im.GetOrigin() == (11.0, 21.5, 5.75)
    assert im.GetSpacing() == (2.0, 3.0, 1.5)
    vel = v2n(im.GetPointData().GetArray("velocity")).reshape(w.shape)
    assert np.array_equal(vel, w, equal_nan=True)
    speed = v2n(im.GetPointData().GetArray("speed"))
    assert np.allclose(speed, np.linalg.norm(w.reshape(-1, 3), axis=1), equal_nan=True)
    # Point (i, j, k) = (3, 2, 1) is the centre of cell (k, j, i) = (1, 2, 3).
    assert im.GetPoint(im.ComputePointId([3, 2, 1])) == (17.0, 27.5, 7.25)

    run("city", "synth", "--style", "midrise-grid", "--size", 200, "--seed", 1, "--out", d / "c.npy")
    run("export", "vtk", "--city", d / "c.npy", "--out", d / "b.vti", "--surfaces", d / "s.vtp")
    b = read(vtk.vtkXMLImageDataReader, d / "b.vti")
    occ = v2n(b.GetCellData().GetArray("occupancy"))
    assert b.GetNumberOfCells() == occ.size and 0 < occ.sum() < occ.size
    s = read(vtk.vtkXMLPolyDataReader, d / "s.vtp")
    assert s.GetNumberOfPolys() > 0
    # The surface is closed except on the ground, where faces are left out on purpose.
    fe = vtk.vtkFeatureEdges()
    fe.SetInputData(s)
    fe.BoundaryEdgesOn()
    fe.FeatureEdgesOff()
    fe.NonManifoldEdgesOff()
    fe.ManifoldEdgesOff()
    fe.Update()
    edges = fe.GetOutput()
    if edges.GetNumberOfPoints():
        assert v2n(edges.GetPoints().GetData())[:, 2].max() == 0.0

    nodes = [
        {"t": i * 0.5, "pos": [i, 2 * i, 30], "vel": [2, 4, 0], "acc": [0, 0, 0],
         "airspeed": 3, "power_w": 100 + i}
        for i in range(4)
    ]
    (d / "p.json").write_text(json.dumps({"format": "geowind-plan/1", "nodes": nodes}))
    run("export", "vtk", "--plan", d / "p.json", "--plan", d / "p.json", "--out", d / "p.vtp")
    p = read(vtk.vtkXMLPolyDataReader, d / "p.vtp")
    assert p.GetNumberOfPoints() == 8 and p.GetNumberOfLines() == 2
    assert list(v2n(p.GetPointData().GetArray("power"))) == [100, 101, 102, 103] * 2
    assert list(v2n(p.GetPointData().GetArray("speed"))) == [np.sqrt(20)] * 8
    assert list(v2n(p.GetCellData().GetArray("plan"))) == [0, 1]
    print(f"ok: VTK {vtk.vtkVersion.GetVTKVersion()} reads wind, occupancy, surfaces and plans")


if __name__ == "__main__":
    main()
