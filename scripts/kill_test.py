"""The full-count kill test (see scripts/kill-test).

For each scene: one uninterrupted run is the reference; then, at each of
`--moments` moments drawn from a seeded generator over the reference's
wall time, a run is started and SIGKILLed. The killed folder must hold:
  * a .pvd that parses, every frame it lists complete (read by
    vtkXMLUnstructuredGridReader, every point and array, all finite);
  * no complete frame it does not list, except the one frame being
    written when the kill came (its .vtu renamed in place, its .pvd entry
    not yet written: the next index after the listed ones);
  * probes.csv and energy.csv on the same number of complete rows.
The folder is then resumed (`--resume`, or `tsph resume DIR` every other
time) when it holds a checkpoint, else restarted with `--force`, and its
histories, frames and collection must equal the reference's byte for
byte, with no .tmp left. Exit status 1 on the first failure.

The shear band runs a second time with frames and checkpoints in pieces
(`--pieces`, one process: `frame_k.pvtu` and its piece `frame_k_0.vtu`,
`checkpoint_0.json` beside the head): every listed .pvtu is read by
vtkXMLPUnstructuredGridReader, no .pvtu but the one in flight is
unlisted, no piece belongs to a frame after it, and the resumed folder is
the reference's byte for byte."""
import argparse
import json
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import vtk
from vtk.util.numpy_support import vtk_to_numpy

ROOT = Path(__file__).resolve().parent.parent
# the binary scripts/kill-test built (target/release/tsph by default)
TSPH = Path(os.environ.get("TSPH_BIN", ROOT / "target" / "release" / "tsph"))
# (name, scene, --set values, frames and checkpoints in pieces)
CASES = [
    ("shear-band", ROOT / "scenes" / "shear-band.json", [], False),
    ("long bar", ROOT / "scenes" / "bar-1d.json",
     ["geometry.lattice.real_counts=[400]", "time.end=0.02"], False),
    ("shear-band in pieces", ROOT / "scenes" / "shear-band.json", [], True),
]


def args_of(sets):
    a = []
    for s in sets:
        a += ["--set", s]
    return a + ["-q", "--checkpoint-every", "25"]


def outputs(d):
    return {p.name: p.read_bytes() for p in sorted(Path(d).iterdir())
            if p.suffix in (".csv", ".vtu", ".pvtu", ".pvd")}


def read_frame(path):
    # a frame in pieces (.pvtu) as ParaView reads it: its pieces appended
    r = (vtk.vtkXMLPUnstructuredGridReader() if path.suffix == ".pvtu"
         else vtk.vtkXMLUnstructuredGridReader())
    r.SetFileName(str(path))
    r.Update()
    g = r.GetOutput()
    n = g.GetNumberOfPoints()
    if n == 0:
        raise ValueError(f"{path.name}: no points")
    pd = g.GetPointData()
    for k in range(pd.GetNumberOfArrays()):
        a = vtk_to_numpy(pd.GetArray(k))
        if a.shape[0] != n or not np.all(np.isfinite(a)):
            raise ValueError(f"{path.name}: array {pd.GetArrayName(k)} incomplete or non-finite")
    return n


def inspect(out, points):
    """What a killed folder holds; raises on anything a user could lose."""
    out = Path(out)
    pvds = list(out.glob("*.pvd"))
    listed = []
    if pvds:
        root = ET.parse(pvds[0]).getroot()
        listed = [d.get("file") for d in root.find("Collection").findall("DataSet")]
    for f in listed:
        if read_frame(out / f) != points:
            raise ValueError(f"{f}: wrong point count")
    pieces = list(out.glob("frame_*_*.vtu"))
    kind = ".pvtu" if pieces or list(out.glob("frame_*.pvtu")) else ".vtu"
    on_disk = sorted(p.name for p in out.glob("frame_*" + kind) if p not in pieces)
    unlisted = [f for f in on_disk if f not in listed]
    in_flight = f"frame_{len(listed):05d}{kind}"
    if unlisted and unlisted != [in_flight]:
        raise ValueError(f"unlisted frames {unlisted} (listed {len(listed)})")
    if unlisted:
        read_frame(out / in_flight)
    # a piece is of a listed frame, or of the one being written
    for p in pieces:
        if int(p.name[6:11]) > len(listed):
            raise ValueError(f"{p.name}: a piece of no frame (listed {len(listed)})")
    rows = []
    for csv in ("probes.csv", "energy.csv"):
        p = out / csv
        if p.exists():
            text = p.read_bytes()
            if text and not text.endswith(b"\n"):
                raise ValueError(f"{csv} ends in a cut row")
            rows.append(text.count(b"\n"))
    if len(rows) == 2 and rows[0] != rows[1]:
        raise ValueError(f"the histories end on different rows: {rows}")
    return len(listed), len(unlisted), rows[0] if rows else 0


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--moments", type=int, default=20)
    ap.add_argument("--seed", type=int, default=20261216)
    opt = ap.parse_args()
    rng = random.Random(opt.seed)
    report = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, scene, sets, in_pieces in CASES:
            whole = Path(tmp) / f"{name}-whole"
            # a run in pieces says so when it starts; a resumed one keeps it
            start = args_of(sets) + (["--pieces"] if in_pieces else [])
            t0 = time.monotonic()
            subprocess.run([TSPH, "run", scene, "--out", whole] + start, check=True)
            wall = time.monotonic() - t0
            reference = outputs(whole)
            first = "frame_00000.pvtu" if in_pieces else "frame_00000.vtu"
            points = read_frame(whole / first)
            tally = {"kills": 0, "resumed": 0, "restarted": 0, "frame_in_flight": 0,
                     "frames_listed_at_kill": [], "wall_s": round(wall, 3)}
            for k in range(opt.moments):
                out = Path(tmp) / f"{name}-{k}"
                at = rng.uniform(0.0, wall)
                child = subprocess.Popen([TSPH, "run", scene, "--out", out] + start)
                time.sleep(at)
                child.send_signal(signal.SIGKILL)
                child.wait()
                tally["kills"] += 1
                try:
                    listed, flight, _ = inspect(out, points) if out.exists() else (0, 0, 0)
                except Exception as e:  # noqa: BLE001 - any failure is reported
                    print(f"FAIL {name}, kill {k} at {at:.3f} s: {e}")
                    return 1
                tally["frame_in_flight"] += flight
                tally["frames_listed_at_kill"].append(listed)
                if (out / "checkpoint.json").exists() or (out / "checkpoint.previous.json").exists():
                    tally["resumed"] += 1
                    cmd = ([TSPH, "resume", out, "-q"] if k % 2 else
                           [TSPH, "run", scene, "--out", out, "--resume"] + args_of(sets))
                else:
                    tally["restarted"] += 1
                    cmd = [TSPH, "run", scene, "--out", out, "--force"] + start
                r = subprocess.run(cmd, capture_output=True, text=True)
                if r.returncode != 0:
                    print(f"FAIL {name}, kill {k}: {cmd[1]} exited {r.returncode}: {r.stderr}")
                    return 1
                got = outputs(out)
                if got.keys() != reference.keys():
                    print(f"FAIL {name}, kill {k}: files {sorted(set(got) ^ set(reference))}")
                    return 1
                for f, b in reference.items():
                    if got[f] != b:
                        print(f"FAIL {name}, kill {k}: {f} differs from the uninterrupted run")
                        return 1
                if list(out.glob("*.tmp")):
                    print(f"FAIL {name}, kill {k}: .tmp left")
                    return 1
            report[name] = tally
            print(f"{name}: {json.dumps(tally)}")
    print("kill test passed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
