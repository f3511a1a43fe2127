#!/usr/bin/env python3
"""tsph against LAMMPS MACHDYN on the same 2D elastic strip (scripts/peer-lammps).

tsph: `tsph bench --dimension 2 --particles P --threads R`, the built-in
2 m x 1 m plane-strain strip (rho 2000 kg/m3, E 80 MPa, nu 0.3, pulled at
+-1 m/s at both ends, free sides, h/dx 1.2, C 0.5): the median of timed
samples of its step, in real-particle-steps per second.

LAMMPS: benches/peer/strip_2d.lmp on the lattice tsph built (the same nx x ny
real counts, so the same spacing dx), kernel radius 2.4 dx (tsph's support
2h), its own time step (`fix smd/adjust_dt 0.1`), run for a warm-up and then
a timed run; its "Loop time" of the timed run gives particle-steps per second.
LAMMPS parallelises over MPI ranks (MACHDYN has no threaded styles), tsph over
threads: the table pairs R threads with R ranks on the same machine.

What is compared, plainly: the cost of one step of each code's elastic
solid SPH at the same particle count, and the cost of a simulated second
(that times the step count, from each code's own time step). tsph's step
also updates its virtual particles (as many as the real ones) in two
half-steps; LAMMPS's TLSPH updates one set per step but computes a
deformation gradient, a polar decomposition and its hourglass force per
pair. The accuracy of the two is not compared here.
"""
import argparse
import json
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
INPUT = ROOT / "benches" / "peer" / "strip_2d.lmp"
LOOP = re.compile(
    r"Loop time of ([0-9.eE+-]+) on (\d+) procs for (\d+) steps with (\d+) atoms")
# strip_2d.lmp's unit of time: 1 m over sqrt(E / rho) = 200 m/s
TIME_UNIT_S = 1.0 / 200.0


def fail(msg):
    print(f"peer-lammps: {msg}", file=sys.stderr)
    sys.exit(1)


def lammps_run(args, out, nx, ny, n, ranks):
    """Runs strip_2d.lmp on `ranks` MPI ranks; returns (rate, dt_s, pairs, steps, loop_s)."""
    steps = max(10, round(args.particle_steps / n))
    warmup = max(2, steps // 10)
    log = out / f"lammps-{n}-{ranks}.log"
    cmd = [args.mpiexec, "-n", str(ranks), args.lmp, "-in", str(INPUT),
           "-var", "nx", str(nx), "-var", "ny", str(ny),
           "-var", "steps", str(steps), "-var", "warmup", str(warmup),
           "-log", str(log), "-screen", "none"]
    r = subprocess.run(cmd, capture_output=True, text=True)
    text = log.read_text() if log.exists() else ""
    if r.returncode != 0:
        tail = "\n".join((text or r.stdout + r.stderr).splitlines()[-5:])
        fail(f"LAMMPS failed on {ranks} rank(s) at {nx} x {ny}:\n{tail}")
    loops = LOOP.findall(text)
    if len(loops) < 2:
        fail(f"{log}: no timed run (\"Loop time\" lines: {len(loops)})")
    loop_s, procs, s, atoms = loops[-1]
    loop_s, s, atoms = float(loop_s), int(s), int(atoms)
    if atoms != n or int(procs) != ranks:
        fail(f"{log}: {atoms} atoms on {procs} procs, expected {n} on {ranks}")
    # the last thermo line (step time dt pairs) before the last loop time
    thermo = [line.split() for line in text[:text.rindex("Loop time")].splitlines()]
    thermo = [t for t in thermo if len(t) == 4 and t[0].isdigit()]
    if not thermo:
        fail(f"{log}: no thermo line")
    dt = float(thermo[-1][2]) * TIME_UNIT_S
    pairs = float(thermo[-1][3])
    return atoms * s / loop_s, dt, pairs, s, loop_s


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--lmp", required=True)
    ap.add_argument("--mpiexec", required=True)
    ap.add_argument("--tsph", required=True)
    ap.add_argument("--out", default=str(ROOT / "out" / "peer-lammps"))
    ap.add_argument("--particles", default="1e4,1e5")
    ap.add_argument("--ranks", default="1,2",
                    help="core counts: tsph threads and LAMMPS MPI ranks")
    ap.add_argument("--particle-steps", type=float, default=2e6,
                    help="LAMMPS's timed work per run (particle-steps)")
    args = ap.parse_args()
    try:
        ranks = [int(r) for r in args.ranks.split(",")]
    except ValueError:
        ranks = []
    if not ranks or min(ranks) < 1:
        fail(f"--ranks {args.ranks}: comma-separated counts >= 1")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    tsph_json = out / "tsph.json"
    subprocess.run([args.tsph, "bench", "--dimension", "2", "--particles", args.particles,
                    "--threads", args.ranks, "--out", str(tsph_json), "--force"], check=True)
    t = json.loads(tsph_json.read_text())

    rows = []
    for size in t["sizes"]:
        nx, ny = size["real_counts"]
        n = size["real_particles"]
        tsph_rate = {e["threads"]: e["real_particle_steps_per_s"] for e in size["threads"]}
        for r in ranks:
            rate, dt, pairs, steps, loop_s = lammps_run(args, out, nx, ny, n, r)
            ratio = tsph_rate[r] / rate
            rows.append({
                "real_particles": n,
                "lattice": [nx, ny],
                "cores": r,
                "tsph_particle_steps_per_s": tsph_rate[r],
                "lammps_particle_steps_per_s": rate,
                "step_ratio": ratio,
                "tsph_dt_s": size["dt_s"],
                "lammps_dt_s": dt,
                "simulated_time_ratio": ratio * size["dt_s"] / dt,
                "tsph_pairs_per_particle": size["pairs_per_real_particle"],
                "lammps_neighbours_per_particle": pairs,
                "lammps_timed_steps": steps,
                "lammps_loop_s": loop_s,
            })
    report = {"machine": t.get("machine"), "problem": "2D elastic strip (tsph bench --dimension 2)",
              "lammps_input": str(INPUT.relative_to(ROOT)), "rows": rows}
    (out / "peer.json").write_text(json.dumps(report, indent=2) + "\n")
    lines = [
        "| real particles | cores | tsph M particle-steps/s | LAMMPS M particle-steps/s "
        "| tsph / LAMMPS per step | Δt tsph / LAMMPS (µs) | tsph / LAMMPS per simulated second "
        "| pairs per particle: tsph (both operators) / LAMMPS |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for w in rows:
        lines.append(
            f"| {w['real_particles']} | {w['cores']} | {w['tsph_particle_steps_per_s'] / 1e6:.2f} "
            f"| {w['lammps_particle_steps_per_s'] / 1e6:.3f} | {w['step_ratio']:.1f} "
            f"| {w['tsph_dt_s'] * 1e6:.1f} / {w['lammps_dt_s'] * 1e6:.1f} "
            f"| {w['simulated_time_ratio']:.1f} "
            f"| {w['tsph_pairs_per_particle']:.1f} / {w['lammps_neighbours_per_particle']:.1f} |")
    table = "\n".join(lines) + "\n"
    (out / "peer.md").write_text(table)
    print(table, end="")


if __name__ == "__main__":
    main()
