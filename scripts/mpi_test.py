#!/usr/bin/env python3
"""The distributed run against one rank, through mpirun (scripts/mpi-test).

For the bar, the shear band and the 3D column: every output file of
`mpirun -n N tsph run` for N = 1..4 is compared byte for byte with the
run of one process without MPI (summary.json field by field, less the
wall time, the throughput, the thread and rank counts and the memory per
particle). Then:
- a 2-rank run of the shear band interrupted by SIGTERM to mpirun, resumed
  on 3 ranks, ends with the bytes of the uninterrupted 1-process run;
- a run resumed from a 1-process checkpoint on 4 ranks, the same;
- the shear band on 3 ranks with every gather of the state split into
  rounds (TSPH_MPI_GATHER_ROUND=1000: the path of gathers beyond MPI's 2^31
  count), the same;
- an unstable scene stops every rank with the diagnosis of one rank (exit
  code 3, the same summary.json), and an output folder that is refused
  stops every rank;
- a write only rank 0 makes that fails (a file-size limit) stops every
  rank with the file named and the earlier frames whole;
- the blocks of recursive coordinate bisection (`--decomposition rcb`),
  the same bytes;
- frames in pieces (`--pieces`) on 1-4 ranks read by VTK's parallel
  reader show one process's frames, also after an interruption on 2
  ranks resumed on 3, and a piece rank 1 cannot write stops every rank;
no mpirun may outlast its timeout (no rank hangs).

Environment: TSPH_MPI_BIN, a tsph binary built with `--features mpi`;
TSPH_PYTHON, a Python with vtk and numpy (for the frames in pieces);
TSPH_MPIRUN, the launcher of the MPI the binary was built against
(default `mpirun`; e.g. `mpirun.mpich` for Debian's MPICH beside its
Open MPI).
"""

import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

BIN = os.environ["TSPH_MPI_BIN"]
# a Python with vtk, for the frames in pieces (scripts/mpi-test sets it)
PYTHON = os.environ.get("TSPH_PYTHON", sys.executable)
ROOT = Path(__file__).resolve().parent.parent
TIMEOUT = 600
# the launcher of the MPI the binary was built against
MPIRUN = os.environ.get("TSPH_MPIRUN", "mpirun")
# no shared-memory transport between the ranks, TCP on this host: Open
# MPI's byte transfer layers, MPICH's UCX transports and its own
# intra-node path (for the tests that limit a rank's file sizes)
TCP_ONLY = {"OMPI_MCA_btl": "self,tcp", "UCX_TLS": "tcp,self", "MPIR_CVAR_NOLOCAL": "1"}
VOLATILE = {
    "wall_time_s",
    "particle_steps_per_s",
    "threads",
    "ranks",
    "bytes_per_real_particle",
}


def mpirun_prefix(n):
    version = subprocess.run(
        [MPIRUN, "--version"], capture_output=True, text=True
    ).stdout
    args = [MPIRUN, "-n", str(n)]
    if "Open MPI" in version or "OpenRTE" in version:
        args += ["--oversubscribe"]
        if os.geteuid() == 0:
            args += ["--allow-run-as-root"]
    return args


def run(args, ranks=None, expect=0, timeout=TIMEOUT, env=None):
    cmd = ([BIN] if ranks is None else mpirun_prefix(ranks) + [BIN]) + args
    t = time.time()
    try:
        p = subprocess.run(
            cmd, cwd=ROOT, capture_output=True, text=True, timeout=timeout,
            env=None if env is None else {**os.environ, **env},
        )
    except subprocess.TimeoutExpired:
        sys.exit(f"FAIL: {' '.join(cmd)} hung for {timeout} s")
    ok = p.returncode == expect if expect == 0 else p.returncode != 0
    if not ok:
        sys.exit(
            f"FAIL: {' '.join(cmd)} exited {p.returncode} (expected "
            f"{'0' if expect == 0 else 'non-zero'}):\n{p.stderr[-2000:]}"
        )
    return p, time.time() - t


def summary(d, also=()):
    s = json.loads((d / "summary.json").read_text())
    return {k: v for k, v in s.items() if k not in VOLATILE and k not in also}, s


def compare(ref, other, what, also=()):
    """Every file of `ref` and `other` the same bytes; summary.json the
    same fields but the volatile ones and `also`."""
    files = sorted(p.relative_to(ref) for p in ref.rglob("*") if p.is_file())
    theirs = sorted(p.relative_to(other) for p in other.rglob("*") if p.is_file())
    if files != theirs:
        sys.exit(f"FAIL: {what}: files differ: {set(files) ^ set(theirs)}")
    for f in files:
        if f.name == "summary.json":
            (a, _), (b, _) = summary(ref, also), summary(other, also)
            if a != b:
                diff = [k for k in a if a[k] != b.get(k)]
                sys.exit(f"FAIL: {what}: summary.json differs in {diff}")
        elif (ref / f).read_bytes() != (other / f).read_bytes():
            sys.exit(f"FAIL: {what}: {f} differs")
    return len(files)


def same_outputs(tmp):
    cases = [
        ("bar-1d", []),
        ("shear-band", []),
        ("confined-column-3d", []),
    ]
    for name, sets in cases:
        scene = f"scenes/{name}.json"
        extra = sum((["--set", s] for s in sets), [])
        ref = tmp / f"{name}-serial"
        _, wall1 = run(["run", scene, "--out", str(ref), "--quiet",
                        "--checkpoint-every", "20"] + extra)
        for n in [1, 2, 3, 4]:
            d = tmp / f"{name}-{n}"
            _, wall = run(["run", scene, "--out", str(d), "--quiet",
                           "--checkpoint-every", "20"] + extra, ranks=n)
            ranks = summary(d)[1].get("ranks")
            if ranks != n:
                sys.exit(f"FAIL: {name} on {n} ranks: summary.json says {ranks}")
            k = compare(ref, d, f"{name} on {n} ranks")
            print(f"{name}: {n} rank(s): {k} files the same as one process "
                  f"({wall:.1f} s against {wall1:.1f} s)")



def gathered_in_rounds(tmp):
    """The shear band on 3 ranks with every gather of the state split in
    rounds of 1000 values (TSPH_MPI_GATHER_ROUND; at scale, the gathers
    beyond MPI's 2^31 count): the same files as one process."""
    scene = "scenes/shear-band.json"
    # the one-process run of the "outputs" part, when it ran
    ref = tmp / "shear-band-serial"
    if not ref.exists():
        run(["run", scene, "--out", str(ref), "--quiet", "--checkpoint-every", "20"])
    d = tmp / "rounds-3"
    run(["run", scene, "--out", str(d), "--quiet", "--checkpoint-every", "20"],
        ranks=3, env={"TSPH_MPI_GATHER_ROUND": "1000"})
    k = compare(ref, d, "shear band on 3 ranks gathered in rounds")
    print(f"shear band: 3 ranks, every gather in rounds of 1000 values: {k} files the same")


def interrupt_and_resume(scene, d, args, mark):
    """Runs `scene` into `d` on 2 ranks, SIGTERMs mpirun once the file
    `mark` is written (a few frames in), checks that the run says it was
    interrupted, and resumes it on 3 ranks (`--checkpoint-every 25`)."""
    cmd = mpirun_prefix(2) + [BIN, "run", scene, "--out", str(d), "--quiet"] + args
    p = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL,
                         stderr=subprocess.DEVNULL)
    deadline = time.time() + TIMEOUT
    while time.time() < deadline and p.poll() is None:
        if (d / mark).exists():
            p.send_signal(signal.SIGTERM)
            break
        time.sleep(0.02)
    try:
        p.wait(timeout=TIMEOUT)
    except subprocess.TimeoutExpired:
        sys.exit(f"FAIL: the interrupted mpirun ({' '.join(args)}) hung")
    status = summary(d)[1]["status"]
    if status != "interrupted":
        sys.exit(f"FAIL: the run to interrupt ({' '.join(args)}) ended {status}")
    run(["resume", str(d), "--quiet", "--checkpoint-every", "25"], ranks=3)


def interrupted(tmp):
    """Interrupted on 2 ranks, resumed on 3."""
    # (the shear band at 41 x 81, some 10 s; checkpoints every 25 steps in
    # both runs, so that the last two are the same periodic ones, as in
    # scripts/kill-test)
    scene = "scenes/shear-band.json"
    every = ["--checkpoint-every", "25", "--set", "geometry.lattice.real_counts=[41,81]"]
    ref = tmp / "band-serial"
    run(["run", scene, "--out", str(ref), "--quiet"] + every)
    d = tmp / "band-interrupted"
    interrupt_and_resume(scene, d, every, "frame_00003.vtu")
    # a resumed run names its scene file by its absolute path
    k = compare(ref, d, "interrupted on 2 ranks, resumed on 3", also={"scene_file"})
    print(f"shear band 41 x 81: interrupted on 2 ranks, resumed on 3: {k} files the same "
          "as one process")



def resumed(tmp):
    """A 1-process checkpoint resumed on 4 ranks."""
    ref = tmp / "shear-band-serial"
    if not ref.exists():
        run(["run", "scenes/shear-band.json", "--out", str(ref), "--quiet",
             "--checkpoint-every", "20"])
    d = tmp / "band-resumed-4"
    shutil.copytree(ref, d)
    run(["resume", str(d), "--quiet", "--checkpoint-every", "20"], ranks=4)
    k = compare(tmp / "shear-band-serial", d, "1-process checkpoint resumed on 4",
                also={"scene_file"})
    print(f"shear band: a 1-process checkpoint resumed on 4 ranks: {k} files the same")



def unstable(tmp):
    """An unstable run: every rank stops with the same diagnosis."""
    sets = ["--set", "discretisation.courant=1.2", "--set",
            "discretisation.allow_unstable_courant=true", "--set", "time.end=0.06"]
    ref = tmp / "unstable-serial"
    run(["run", "scenes/bar-1d-elastic.json", "--out", str(ref), "--quiet"] + sets,
        expect=3)
    for n in [2, 4]:
        d = tmp / f"unstable-{n}"
        p, _ = run(["run", "scenes/bar-1d-elastic.json", "--out", str(d), "--quiet"]
                   + sets, ranks=n, expect=3)
        a, b = summary(ref)[0], summary(d)[0]
        if a != b or a["status"] != "unstable":
            sys.exit(f"FAIL: unstable on {n} ranks: {b.get('diagnosis')}")
        if p.stderr.count("tsph: error:") != 1:
            sys.exit(f"FAIL: unstable on {n} ranks: the error is not told once:\n{p.stderr}")
    print("unstable bar: every rank stops with the 1-process diagnosis "
          f"({a['diagnosis'][:60]}...)")



def refused(tmp):
    """A refused output folder stops every rank."""
    d = tmp / "refused"
    run(["run", "scenes/bar-1d.json", "--out", str(d), "--quiet"])
    p, _ = run(["run", "scenes/bar-1d.json", "--out", str(d), "--quiet"],
               ranks=3, expect=1, timeout=120)
    if "tsph: error:" not in p.stderr:
        sys.exit(f"FAIL: a refused folder gave no message:\n{p.stderr}")
    print("a refused output folder: every rank stops, the message told")


def write_failure(tmp):
    """A write only rank 0 makes fails (a file-size limit, `ulimit -f`,
    between the largest frame and the first checkpoint, with SIGXFSZ
    ignored so that the write returns EFBIG): every rank stops (rank 0
    aborts the others, which wait in the next exchange), the file is named,
    and what was written before is whole; one process meets the same."""
    scene = "scenes/shear-band.json"
    args = ["run", scene, "--quiet", "--checkpoint-every", "100",
            "--set", "time.end=0.01"]
    ref = tmp / "limit-serial"
    run(args + ["--out", str(ref)])
    frames = sorted(ref.glob("frame_*.vtu"))
    largest = max(f.stat().st_size for f in frames)
    checkpoint = (ref / "checkpoint.json").stat().st_size
    if not largest < checkpoint:
        sys.exit(f"FAIL: the test needs a checkpoint ({checkpoint} B) larger than "
                 f"every frame ({largest} B)")
    kib = (largest + checkpoint) // 2 // 1024
    # the limit on the process of rank 0 only (the writer): on mpirun it
    # would also cut the launcher's own shared-memory files; and no
    # shared-memory transport between the ranks (OpenMPI's, which sizes its
    # segment with ftruncate under the limit; MPICH's UCX, whose worker
    # then fails to start), TCP on this host instead
    limited = (f"rank=${{OMPI_COMM_WORLD_RANK:-${{PMI_RANK:-0}}}}; "
               f"if [ \"$rank\" = 0 ]; then trap '' XFSZ; ulimit -f {kib}; fi; "
               "exec \"$@\"")
    for ranks in [None, 3]:
        d = tmp / f"limit-{ranks or 1}"
        wrapped = ["bash", "-c", limited, "bash", BIN] + args + ["--out", str(d)]
        cmd = wrapped if ranks is None else mpirun_prefix(ranks) + wrapped
        env = {**os.environ, **TCP_ONLY}
        try:
            p = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True,
                               timeout=120, env=env)
        except subprocess.TimeoutExpired:
            sys.exit(f"FAIL: a failed write on {ranks or 1} rank(s) hung")
        what = f"a failed write on {ranks or 1} rank(s)"
        if p.returncode == 0:
            sys.exit(f"FAIL: {what} exited 0")
        if "checkpoint" not in p.stderr or "tsph: error:" not in p.stderr:
            sys.exit(f"FAIL: {what} did not name the file:\n{p.stderr[-2000:]}")
        left = [f.name for f in d.glob("checkpoint*")]
        if left:
            sys.exit(f"FAIL: {what} left {left}")
        written = sorted(d.glob("frame_*.vtu"))
        if not written:
            sys.exit(f"FAIL: {what}: no frame before the failure")
        for f in written:
            if f.read_bytes() != (ref / f.name).read_bytes():
                sys.exit(f"FAIL: {what}: {f.name} is not the whole frame")
        print(f"{what}: exit {p.returncode}, the file named, {len(written)} earlier "
              "frames whole")


def frames_equal(a, b, what):
    """The frames of `a` and `b` the same as ParaView reads them
    (scripts/frames_equal.py, with the Python of TSPH_PYTHON: vtk)."""
    p = subprocess.run([PYTHON, str(ROOT / "scripts/frames_equal.py"), str(a), str(b)],
                       capture_output=True, text=True, timeout=TIMEOUT)
    if p.returncode != 0:
        sys.exit(f"FAIL: {what}: {p.stdout}{p.stderr[-2000:]}")
    return p.stdout.strip()


def same_histories(a, b, what):
    for f in ["probes.csv", "energy.csv"]:
        if (a / f).read_bytes() != (b / f).read_bytes():
            sys.exit(f"FAIL: {what}: {f} differs")


def pieces(tmp):
    """Frames and checkpoints in pieces (`--pieces`): on 1-4 ranks each
    rank writes its piece of every frame and its part of every checkpoint,
    rank 0 the .pvtu and the checkpoint's head naming them; VTK's parallel
    reader shows the frames of one process (every point, field and cell),
    and the histories are the same bytes. Then a run in pieces interrupted
    on 2 ranks and resumed from its parts on 3, the same; and a piece that
    a rank other than 0 cannot write stops every rank with that file
    named."""
    for name in ["shear-band", "confined-column-3d"]:
        scene = f"scenes/{name}.json"
        ref = tmp / f"{name}-serial"
        if not ref.exists():
            run(["run", scene, "--out", str(ref), "--quiet", "--checkpoint-every", "20"])
        for n in [1, 2, 3, 4]:
            d = tmp / f"{name}-pieces-{n}"
            run(["run", scene, "--out", str(d), "--quiet", "--checkpoint-every", "20",
                 "--pieces"], ranks=n)
            what = f"{name} in pieces on {n} ranks"
            said = frames_equal(ref, d, what)
            same_histories(ref, d, what)
            pvtus = sorted(d.glob("frame_*.pvtu"))
            got = sorted(f.name for f in d.glob("frame_*_*.vtu"))
            want = sorted(f"{p.stem}_{r}.vtu" for p in pvtus for r in range(n))
            if not pvtus or got != want:
                sys.exit(f"FAIL: {what}: pieces {got[:6]}... against {want[:6]}...")
            head = json.loads((d / "checkpoint.json").read_text())["checkpoint"]
            parts = [f"checkpoint_{r}.json" for r in range(n)]
            if head.get("pieces") != n or not all((d / f).is_file() for f in parts):
                sys.exit(f"FAIL: {what}: the checkpoint is not in {n} parts")
            print(f"{what}: {said} as one process's, {len(got)} pieces")
    # interrupted on 2 ranks, resumed on 3
    scene = "scenes/shear-band.json"
    every = ["--checkpoint-every", "25", "--set", "geometry.lattice.real_counts=[41,81]"]
    ref = tmp / "band-serial"
    if not ref.exists():
        run(["run", scene, "--out", str(ref), "--quiet"] + every)
    d = tmp / "band-pieces-interrupted"
    interrupt_and_resume(scene, d, every + ["--pieces"], "frame_00003.pvtu")
    what = "in pieces, interrupted on 2 ranks, resumed on 3"
    said = frames_equal(ref, d, what)
    same_histories(ref, d, what)
    print(f"shear band 41 x 81 {what}: {said} as one process's")
    # a piece rank 1 cannot write (a file-size limit of 1 KiB on its
    # process only, SIGXFSZ ignored; TCP between the ranks, as in
    # write_failure)
    limited = ("rank=${OMPI_COMM_WORLD_RANK:-${PMI_RANK:-0}}; "
               "if [ \"$rank\" = 1 ]; then trap '' XFSZ; ulimit -f 1; fi; "
               "exec \"$@\"")
    d = tmp / "pieces-limit"
    cmd = mpirun_prefix(3) + ["bash", "-c", limited, "bash", BIN, "run", scene,
                              "--out", str(d), "--quiet", "--pieces"]
    env = {**os.environ, **TCP_ONLY}
    try:
        p = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True,
                           timeout=120, env=env)
    except subprocess.TimeoutExpired:
        sys.exit("FAIL: a piece rank 1 could not write hung the run")
    if p.returncode == 0 or "frame_00000_1.vtu" not in p.stderr:
        sys.exit(f"FAIL: a piece rank 1 could not write: exit {p.returncode}:\n"
                 f"{p.stderr[-2000:]}")
    if list(d.glob("frame_*.pvtu")):
        sys.exit("FAIL: a frame whose piece failed is listed")
    print(f"a piece rank 1 cannot write: exit {p.returncode}, the file named, "
          "no frame listed")


def bisected(tmp):
    """Recursive coordinate bisection (`--decomposition rcb`): the shear
    band in quadrants on 4 ranks and on 3, the 3D column on 4, every
    output file the same bytes as one process; and a 3-rank run in pieces
    with bisected blocks, its frames those of one process."""
    for name, n in [("shear-band", 4), ("shear-band", 3), ("confined-column-3d", 4)]:
        scene = f"scenes/{name}.json"
        ref = tmp / f"{name}-serial"
        if not ref.exists():
            run(["run", scene, "--out", str(ref), "--quiet", "--checkpoint-every", "20"])
        d = tmp / f"{name}-rcb-{n}"
        run(["run", scene, "--out", str(d), "--quiet", "--checkpoint-every", "20",
             "--decomposition", "rcb"], ranks=n)
        k = compare(ref, d, f"{name} bisected on {n} ranks")
        print(f"{name}: bisected on {n} ranks: {k} files the same as one process")
    scene = "scenes/shear-band.json"
    d = tmp / "shear-band-rcb-pieces"
    run(["run", scene, "--out", str(d), "--quiet", "--checkpoint-every", "20",
         "--decomposition", "rcb", "--pieces"], ranks=3)
    said = frames_equal(tmp / "shear-band-serial", d, "bisected in pieces")
    same_histories(tmp / "shear-band-serial", d, "bisected in pieces")
    print(f"shear-band: bisected on 3 ranks in pieces: {said} as one process's")


PARTS = {
    "outputs": same_outputs,
    "interrupted": interrupted,
    "resumed": resumed,
    "rounds": gathered_in_rounds,
    "unstable": unstable,
    "refused": refused,
    "write_failure": write_failure,
    "pieces": pieces,
    "rcb": bisected,
}


def main():
    parts = sys.argv[1:] or list(PARTS)
    tmp = Path(tempfile.mkdtemp(prefix="tsph-mpi-"))
    for part in parts:
        PARTS[part](tmp)
    shutil.rmtree(tmp)
    print("mpi test passed")


if __name__ == "__main__":
    main()
