#!/usr/bin/env python3
"""Whether two tsph output folders show the same frames, read as ParaView
reads them: every frame their .pvd lists, a whole frame (.vtu) by
vtkXMLUnstructuredGridReader, a frame in pieces (.pvtu, `tsph run
--pieces`) by vtkXMLPUnstructuredGridReader, which appends its pieces.

Points are matched by their reference position (the bits of x, y, z): a
point on a cut between pieces is in each piece with a cell there, and must
carry the same values in each. Two frames are the same when they have the
same times, the same points with the same bits in every point array, and
the same cells (as lists of corner positions), each once.

    frames_equal.py WHOLE_DIR PIECES_DIR     (exits 1 with the difference)

Needs Python with vtk and numpy (the .venv of scripts/test). Used by
scripts/mpi_test.py.
"""

import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import vtk
from vtk.util.numpy_support import vtk_to_numpy


def listed(out):
    pvds = list(out.glob("*.pvd"))
    assert len(pvds) == 1, pvds
    sets = ET.parse(pvds[0]).getroot().find("Collection").findall("DataSet")
    return [(float(d.get("timestep")), d.get("file")) for d in sets]


def shown(path):
    if path.suffix == ".pvtu":
        reader = vtk.vtkXMLPUnstructuredGridReader()
    else:
        reader = vtk.vtkXMLUnstructuredGridReader()
    reader.SetFileName(str(path))
    reader.Update()
    grid = reader.GetOutput()
    coords = vtk_to_numpy(grid.GetPoints().GetData()).astype(np.float64)
    keys = [c.tobytes() for c in coords]
    pd = grid.GetPointData()
    arrays = {}
    for k in range(pd.GetNumberOfArrays()):
        a = pd.GetArray(k)
        v = vtk_to_numpy(a).reshape(grid.GetNumberOfPoints(), -1)
        arrays[a.GetName()] = v
    points = {}
    for i, key in enumerate(keys):
        values = tuple((name, v[i].tobytes()) for name, v in sorted(arrays.items()))
        if key in points and points[key] != values:
            sys.exit(f"FAIL: {path}: a point shared by two pieces differs")
        points[key] = values
    cells = []
    for c in range(grid.GetNumberOfCells()):
        ids = grid.GetCell(c).GetPointIds()
        cells.append(tuple(keys[ids.GetId(j)] for j in range(ids.GetNumberOfIds())))
    cells.sort()
    return points, cells


def main():
    a, b = Path(sys.argv[1]), Path(sys.argv[2])
    fa, fb = listed(a), listed(b)
    if [t for t, _ in fa] != [t for t, _ in fb]:
        sys.exit(f"FAIL: {a} and {b} list frames at other times")
    for (_, x), (_, y) in zip(fa, fb):
        (pa, ca), (pb, cb) = shown(a / x), shown(b / y)
        if len(pa) != len(pb) or pa != pb:
            sys.exit(f"FAIL: {b / y}: its points or fields differ from {a / x}")
        if ca != cb:
            sys.exit(f"FAIL: {b / y}: its cells differ from {a / x}")
    print(f"{len(fa)} frames the same")


main()
