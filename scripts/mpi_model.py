#!/usr/bin/env python3
"""The modelled parallel efficiency of a distributed 3D elastic run
(scripts/mpi-model): the halo per cut from the plan the code builds
(`tsph check --ranks`), the interior work from `tsph bench` on this machine,
a network of bandwidth B and latency L as parameters.

    scripts/mpi-model [--bandwidth GB/s] [--latency us] [--out DIR]

Assumptions (stated in the report):
- a cube of n^3 real particles (N = n^3), the 3D column's discretisation
  (elastic, tensor-product kernel, h/dx 0.9): the halo depth in lattice
  layers per cut is measured on the column's own cuts (slabs along its
  long axis: sections of 5 x 5 real, 4 x 4 virtual particles) and taken as
  the same for any section;
- a rank's step time is its N/P particles at the one-core throughput
  measured here (`tsph bench --dimension 3 --threads 1`), the same per core
  on the cluster;
- per step, two halo exchanges (virtual set between the two steps, real set
  after the step), each a message to and from every neighbour, not
  overlapped with the work; one reduction of the energy account (9 exact
  sums, 9 x 69 x 8 B) and one broadcast (rank 0's interrupt/clock
  decision) over a binary tree, 2 log2 P and log2 P messages;
- slabs (built, the default): two neighbours, a cut of n^2 particles,
  valid while a slab is at least the halo depth thick (n/P >= depth); RCB
  (recursive coordinate bisection, built as `--decomposition rcb`, here
  modelled): cubes of side n/P^(1/3), six faces of halo and 26
  neighbours;
- memory: the model counts the traffic of a rank that stores only its
  block and halo. The runs built today keep every array of the whole body
  on every rank (the setup is replicated), so a rank needs the whole
  body's memory: the model is the target, not today's footprint.
"""

import argparse
import json
import math
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BIN = ROOT / "target" / "release" / "tsph"


def tsph(*args):
    p = subprocess.run([str(BIN), *args], cwd=ROOT, capture_output=True, text=True)
    if p.returncode != 0:
        sys.exit(f"tsph {' '.join(args)}: {p.stderr}")
    return p.stdout


def measured_depths():
    """Halo layers per cut (real, virtual) and values per halo particle,
    from an interior rank of the 3D column on 4 ranks (slabs along its long
    axis: sections of 5 x 5 real, 4 x 4 virtual particles)."""
    r = json.loads(tsph("check", "scenes/confined-column-3d.json", "--ranks", "4"))
    d = r["decomposition"]
    interior = d["per_rank"][1]
    real_section, virt_section = 5 * 5, 4 * 4
    return {
        "real_layers": interior["real_halo"] / 2 / real_section,
        "virtual_layers": interior["virtual_halo"] / 2 / virt_section,
        "real_values": d["values_per_real_halo_particle"],
        "virtual_values": d["values_per_virtual_halo_particle"],
        "source": "tsph check scenes/confined-column-3d.json --ranks 4, rank 1",
    }


def measured_rate():
    """Real-particle-steps per second on one core here."""
    out = tsph("bench", "--dimension", "3", "--particles", "1e5", "--threads", "1",
               "--samples", "5")
    rep = json.loads(out)
    return rep["sizes"][0]["threads"][0]["real_particle_steps_per_s"]


def efficiency(n, p, rate, dep, bw, lat, layout):
    """Parallel efficiency and communication share of one step."""
    N = n ** 3
    work = N / p / rate
    if p == 1:
        return 1.0, 0.0
    if layout == "slabs":
        if n / p < max(dep["real_layers"], dep["virtual_layers"]):
            return None, None
        section = n * n
        faces, neighbours = 2, 2
    else:
        m = n / p ** (1 / 3)
        if m < 2 * max(dep["real_layers"], dep["virtual_layers"]):
            return None, None
        section = m * m
        faces, neighbours = 6, min(26, p - 1)
    real_bytes = faces * section * dep["real_layers"] * dep["real_values"] * 8
    virt_bytes = faces * section * dep["virtual_layers"] * dep["virtual_values"] * 8
    # each exchange: one message per neighbour, sent and received
    comm = 2 * neighbours * lat + (real_bytes + virt_bytes) / bw
    tree = math.ceil(math.log2(p))
    comm += 2 * tree * (lat + 9 * 69 * 8 / bw) + tree * lat
    return work / (work + comm), comm / (work + comm)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bandwidth", type=float, default=10.0, help="GB/s per link")
    ap.add_argument("--latency", type=float, default=2.0, help="microseconds")
    ap.add_argument("--out", default="docs/performance")
    a = ap.parse_args()
    if not BIN.exists():
        subprocess.run(["cargo", "build", "--release", "-q", "-p", "tsph-cli"],
                       cwd=ROOT, check=True)
    bw, lat = a.bandwidth * 1e9, a.latency * 1e-6
    dep = measured_depths()
    rate = measured_rate()
    sizes = [(100, "1e6"), (215, "1e7"), (464, "1e8"), (1000, "1e9")]
    ranks = [1, 2, 8, 64, 512, 1024]
    rows = []
    for n, label in sizes:
        for layout in ("slabs", "rcb"):
            effs = [efficiency(n, p, rate, dep, bw, lat, layout)[0] for p in ranks]
            rows.append({"particles": label, "n": n, "layout": layout, "efficiency": effs})
    report = {
        "bandwidth_GB_s": a.bandwidth,
        "latency_us": a.latency,
        "one_core_particle_steps_per_s": rate,
        "halo": dep,
        "ranks": ranks,
        "rows": rows,
        "assumptions": __doc__.split("Assumptions (stated in the report):")[1].strip(),
    }
    out = ROOT / a.out
    out.mkdir(parents=True, exist_ok=True)
    (out / "mpi-model.json").write_text(json.dumps(report, indent=2) + "\n")
    fmt = lambda e: "—" if e is None else f"{100 * e:.0f} %"
    lines = [
        "# Modelled parallel efficiency of a distributed 3D elastic run",
        "",
        f"Generated by `scripts/mpi-model --bandwidth {a.bandwidth:g} --latency {a.latency:g}`"
        " (do not edit by hand).",
        "",
        f"- one-core throughput measured here: {rate:.3g} real-particle-steps/s "
        "(`tsph bench --dimension 3 --particles 1e5 --threads 1`);",
        f"- halo per cut: {dep['real_layers']:.2f} layers of real particles "
        f"({dep['real_values']} values each), {dep['virtual_layers']:.2f} layers of "
        f"virtual ones ({dep['virtual_values']} values each), from `{dep['source']}`;",
        f"- network: {a.bandwidth:g} GB/s per link, {a.latency:g} µs per message.",
        "",
        "| particles | layout | " + " | ".join(f"P = {p}" for p in ranks) + " |",
        "|---|---|" + "---|" * len(ranks),
    ]
    for r in rows:
        name = "slabs (built)" if r["layout"] == "slabs" else "RCB (model)"
        lines.append(f"| {r['particles']} | {name} | "
                     + " | ".join(fmt(e) for e in r["efficiency"]) + " |")
    lines += ["", "— : the layout cannot split the body that far (a slab or a",
              "block thinner than its halo).", "", "Assumptions:", ""]
    lines += [l for l in report["assumptions"].splitlines()]
    (out / "mpi-model.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("scripts/mpi-model: no matplotlib: the figure is not drawn", file=sys.stderr)
        return
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    colours = {"1e6": "C0", "1e7": "C1", "1e8": "C2", "1e9": "C3"}
    for r in rows:
        xs = [p for p, e in zip(ranks, r["efficiency"]) if e is not None]
        ys = [e for e in r["efficiency"] if e is not None]
        style = "-o" if r["layout"] == "slabs" else "--s"
        label = f"{r['particles']} {'slabs' if r['layout'] == 'slabs' else 'RCB (model)'}"
        ax.plot(xs, ys, style, color=colours[r["particles"]], label=label, ms=4)
    ax.set_xscale("log", base=2)
    ax.set_xlabel("ranks P")
    ax.set_ylabel("parallel efficiency")
    ax.set_ylim(0, 1.05)
    ax.set_title(f"3D elastic, {a.bandwidth:g} GB/s, {a.latency:g} µs (modelled)")
    ax.legend(fontsize=7, ncol=2)
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    for ext in ("png", "svg"):
        fig.savefig(out / f"mpi-model.{ext}", dpi=120)
    print(f"figure: {out}/mpi-model.png, .svg")


if __name__ == "__main__":
    main()
