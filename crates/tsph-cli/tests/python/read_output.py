"""Reads a tsph output folder with real VTK readers and prints what it found
as JSON: the .pvd collection (times and files, parsed as XML) and the last
frame read by vtkXMLUnstructuredGridReader, or vtkXMLPUnstructuredGridReader
for a frame in pieces (.pvtu), as ParaView reads them (point count,
coordinates, every point array). Used by tests/cli.rs."""
import json
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import vtk
from vtk.util.numpy_support import vtk_to_numpy

out = Path(sys.argv[1])
pvds = list(out.glob("*.pvd"))
assert len(pvds) == 1, pvds
root = ET.parse(pvds[0]).getroot()
sets = root.find("Collection").findall("DataSet")
times = [float(d.get("timestep")) for d in sets]
files = [d.get("file") for d in sets]
if files[-1].endswith(".pvtu"):
    reader = vtk.vtkXMLPUnstructuredGridReader()
else:
    reader = vtk.vtkXMLUnstructuredGridReader()
reader.SetFileName(str(out / files[-1]))
reader.Update()
grid = reader.GetOutput()
pd = grid.GetPointData()
arrays = {}
for k in range(pd.GetNumberOfArrays()):
    a = pd.GetArray(k)
    arrays[a.GetName()] = {
        "components": a.GetNumberOfComponents(),
        "values": vtk_to_numpy(a).reshape(-1).tolist(),
    }
print(json.dumps({
    "times": times,
    "files": files,
    "points": grid.GetNumberOfPoints(),
    "cells": grid.GetNumberOfCells(),
    "coords": vtk_to_numpy(grid.GetPoints().GetData()).reshape(-1).tolist(),
    "arrays": arrays,
}))
