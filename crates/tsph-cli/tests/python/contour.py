"""Runs ParaView's everyday filters on the last frame of a tsph output folder
with Python's VTK, as a user would in ParaView, and prints what they gave as
JSON: the cell types, a Contour of a point array at the middle of its range
(vtkContourFilter), the boundary Surface (vtkDataSetSurfaceFilter) and a
Plot Over Line through the body (vtkProbeFilter on a vtkLineSource, the
filter ParaView's Plot Over Line runs), with how many of the line's samples
fell inside a cell. Used by tests/cli.rs.

usage: contour.py OUTPUT_DIR ARRAY"""
import json
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import vtk
from vtk.util.numpy_support import vtk_to_numpy

out = Path(sys.argv[1])
name = sys.argv[2]
pvd = next(out.glob("*.pvd"))
files = [d.get("file") for d in ET.parse(pvd).getroot().find("Collection").findall("DataSet")]
reader = vtk.vtkXMLUnstructuredGridReader()
reader.SetFileName(str(out / files[-1]))
reader.Update()
grid = reader.GetOutput()
grid.GetPointData().SetActiveScalars(name)
values = vtk_to_numpy(grid.GetPointData().GetArray(name))
lo, hi = float(values.min()), float(values.max())

contour = vtk.vtkContourFilter()
contour.SetInputData(grid)
contour.SetInputArrayToProcess(0, 0, 0, vtk.vtkDataObject.FIELD_ASSOCIATION_POINTS, name)
contour.SetValue(0, 0.5 * (lo + hi))
contour.Update()
iso = contour.GetOutput()

surface = vtk.vtkDataSetSurfaceFilter()
surface.SetInputData(grid)
surface.Update()

b = grid.GetBounds()
line = vtk.vtkLineSource()
# through the middle of the body, from just inside one end of its longest
# axis to just inside the other
axis = max(range(3), key=lambda d: b[2 * d + 1] - b[2 * d])
mid = [0.5 * (b[2 * d] + b[2 * d + 1]) for d in range(3)]
p0, p1 = list(mid), list(mid)
span = b[2 * axis + 1] - b[2 * axis]
p0[axis] = b[2 * axis] + 1e-6 * span
p1[axis] = b[2 * axis + 1] - 1e-6 * span
line.SetPoint1(p0)
line.SetPoint2(p1)
line.SetResolution(200)
probe = vtk.vtkProbeFilter()
probe.SetInputConnection(line.GetOutputPort())
probe.SetSourceData(grid)
probe.Update()
mask = vtk_to_numpy(probe.GetOutput().GetPointData().GetArray("vtkValidPointMask"))
sampled = vtk_to_numpy(probe.GetOutput().GetPointData().GetArray(name))

print(json.dumps({
    "points": grid.GetNumberOfPoints(),
    "cells": grid.GetNumberOfCells(),
    "cell_types": sorted({grid.GetCellType(k) for k in range(grid.GetNumberOfCells())}),
    "range": [lo, hi],
    "contour_points": iso.GetNumberOfPoints(),
    "contour_cells": iso.GetNumberOfCells(),
    "surface_cells": surface.GetOutput().GetNumberOfCells(),
    "line_samples": int(mask.size),
    "line_valid": int(mask.sum()),
    "line_values": sampled.reshape(-1).tolist() if sampled.ndim == 1 else [],
}))
