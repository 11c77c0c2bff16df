"""Speed and memory of the precompute, with the floor its operation counts imply.

    .venv/bin/python benchmarks/precompute_speed.py [--large]

Prints, for this machine (core count shown):
- Method M bake of a 512 × 512 field into 501 × 501 tables, max-L 8, 81 wavelengths
  (target ≤ 15 s wall, ≤ 2 GB peak): wall time, the floor implied by its FFT, phasor and
  window counts at this machine's throughputs, their ratio and the peak memory. The
  throughputs are measured on the bake's own kernels and shapes, run by as many threads at
  once as the bake runs, so the floor is what the counted work costs on all cores. The rates
  are measured before and after each bake and the better of the two taken, so each bake is set
  against the machine as it was then; of three bakes the median ratio is shown;
- Method BR for 10 000 direction pairs on a 100 × 100 field (target ≤ 10 s);
- with ``--large``: a 4096 × 4096 field into 101 × 101 tables, max-L 4 (wall, floor, peak).
Each measurement runs in a fresh subprocess so peak memory (ru_maxrss) is its own (the field
comes from a file; the imports and the loaded field account for ≈ 0.25 GB + the field); the
clock starts after the imports.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

#: The two bakes: field size (px), table resolution, max-L.
CASES = {"512": (512, 501, 8), "4096": (4096, 101, 4)}


def _field(path: str):
    """The benchmark's finger field, from the file :func:`write_field` wrote."""
    import numpy as np

    from precompute.heightfield import HeightField

    return HeightField(np.load(path), 0.1, "finger")


def write_field(size_px: str, path: str) -> dict:
    """Generate the finger field into ``path``, in a process of its own: generating a 4096² one peaks at
    2.4 GB, and a process forked from one that large starts with that peak as its own ru_maxrss."""
    import numpy as np

    from precompute.procedural import finger_nanostructure

    field = finger_nanostructure(int(size_px), 0.1, ridge_spacing_um=1.2, height_um=0.44, seed=0, ridge_axis="x")
    np.save(path, field.heights_um)
    return {}


def measure_bake(case: str, path: str) -> dict:
    import resource

    from precompute.chebyshev import bake_chebyshev
    from precompute.gridspectrum import FlopCount, default_workers
    from precompute.spectra import spectral_weights
    from precompute.texgrid import TexelGrid

    size, resolution, max_L = CASES[case]
    field = _field(path)
    spectral_weights("E")  # loads colour-science (≈ 0.6 s), once per process: not part of a bake
    counts = FlopCount()
    start = time.perf_counter()
    tables = bake_chebyshev(field, max_L=max_L, grid=TexelGrid.from_size(resolution), counts=counts)
    seconds = time.perf_counter() - start
    return {
        "seconds": seconds,
        "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "threads": default_workers(),
        "nodes": tables.meta["node_count"],
        "ffts": counts.ffts,
        "fft_points": counts.fft_points,
        "window_macs": counts.window_macs,
        "phasors": counts.phasors,
    }


def measure_throughputs(case: str, path: str) -> dict:
    """Rates of the three kernels, on the bake's shapes, with every bake thread running them at once."""
    import math
    from concurrent.futures import ThreadPoolExecutor

    import numpy as np
    import scipy.fft

    from precompute.coherence import default_sigma_s_um
    from precompute.gridspectrum import SpectrumGrid, Workspace, default_workers, phasor
    from precompute.texgrid import TexelGrid

    size, resolution, max_L = CASES[case]
    field = _field(path)
    heights = field.centred()
    threads = default_workers()
    g = TexelGrid.from_size(resolution).samples()
    sigma = default_sigma_s_um(field.size_um)
    grid = SpectrumGrid.prepare(heights, field.pixel_size_um, g, g, sigma, threads=threads)
    k = grid.stack
    kappas = np.linspace(-2.0, -0.1, k) / 0.55
    windows = [grid.window(lam) for lam in (0.40, 0.55, 0.70)]
    fft_workers = max(1, default_workers() // threads)
    spaces = [Workspace() for _ in range(threads)]
    stacks = [s.array("phases", (k, size, size), np.complex64) for s in spaces]
    for stack in stacks:
        for row, kappa in enumerate(kappas):
            phasor(grid.scale, grid.offset, kappa, stack[row])

    def rate(work, per_call: float, repeat: int = 5) -> float:
        """Items per second with every thread running ``work(thread)`` at once (best of ``repeat``)."""
        with ThreadPoolExecutor(threads) as pool:
            list(pool.map(work, range(threads)))  # warm: first touches, plans
            best = math.inf
            for _ in range(repeat):
                start = time.perf_counter()
                list(pool.map(work, range(threads)))
                best = min(best, time.perf_counter() - start)
        return threads * per_call / best

    def phasors(t):
        for row, kappa in enumerate(kappas):
            phasor(grid.scale, grid.offset, kappa, stacks[t][row])

    def ffts(t):
        # There and back, in place: repeated inverse transforms alone would scale the data into denormals.
        scipy.fft.ifft2(stacks[t], axes=(-2, -1), workers=fft_workers, overwrite_x=True)
        scipy.fft.fft2(stacks[t], axes=(-2, -1), workers=fft_workers, overwrite_x=True)

    def window_products(t):
        for window in windows:
            window.apply(stacks[t], spaces[t])

    macs = k * sum(w.macs(size, size) for w in windows)
    return {
        "phasor_per_s": rate(phasors, k * size * size),
        "fft_points_per_s": rate(ffts, 2 * k * size * size),
        "window_macs_per_s": rate(window_products, macs),
    }


def measure_reference() -> dict:
    import numpy as np

    from precompute.procedural import finger_nanostructure
    from precompute.reference import reference_xyz

    field = finger_nanostructure(100, 0.1, ridge_spacing_um=1.2, height_um=0.44, seed=1, ridge_axis="x")
    rng = np.random.default_rng(0)
    d = rng.normal(size=(20000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    d[:, 2] = np.abs(d[:, 2])
    start = time.perf_counter()
    reference_xyz(field.heights_um, field.pixel_size_um, d[:10000], d[10000:])
    return {"seconds": time.perf_counter() - start}


def _cpu_ticks() -> tuple[int, int] | None:
    """(stolen, all) CPU ticks since boot from /proc/stat, where the system has it."""
    try:
        with open("/proc/stat") as stat:
            ticks = [int(t) for t in stat.readline().split()[1:]]
    except (OSError, ValueError):
        return None
    return (ticks[7] if len(ticks) > 7 else 0), sum(ticks)


def _in_subprocess(*args: str) -> dict:
    """A measurement in a fresh process, with the share of CPU time the hypervisor took meanwhile
    (``steal``): on a shared virtual machine a share above a few per cent makes a wall time mean little."""
    before = _cpu_ticks()
    out = subprocess.run([sys.executable, __file__, "--measure", *args], capture_output=True, text=True, check=True)
    after = _cpu_ticks()
    result = json.loads(out.stdout.strip().splitlines()[-1])
    if before is not None and after is not None and after[1] > before[1]:
        result["steal"] = (after[0] - before[0]) / (after[1] - before[1])
    return result


def report_bake(case: str, targets: str, repeat: int) -> None:
    import tempfile

    from precompute.gridspectrum import FlopCount

    size, resolution, max_L = CASES[case]
    with tempfile.TemporaryDirectory() as tmp:
        path = str(Path(tmp) / "field.npy")
        _in_subprocess("field", str(size), path)
        # Kernel rates measured before and after every bake (the best of the two each): on a shared
        # machine the rates drift by 1.5× over a minute, so each bake is set against its own.
        measured = [_in_subprocess("throughputs", case, path)]
        bakes = []
        for _ in range(repeat):
            bakes.append(_in_subprocess("bake", case, path))
            measured.append(_in_subprocess("throughputs", case, path))
    runs = []
    for bake, before, after in zip(bakes, measured[:-1], measured[1:], strict=True):
        rates = {key: max(before[key], after[key]) for key in before}
        counts = FlopCount(bake["ffts"], bake["fft_points"], bake["window_macs"], bake["phasors"])
        floor = counts.floor_seconds(rates["fft_points_per_s"], rates["window_macs_per_s"], rates["phasor_per_s"])
        runs.append((bake["seconds"] / floor, bake, rates, floor))
    ratio, bake, rates, floor = sorted(runs, key=lambda run: run[0])[len(runs) // 2]  # the median run
    peak_mb = max(b["peak_mb"] for b in bakes)
    print(f"Method M bake, {size}² field → {resolution}² tables, max-L {max_L}, 81 wavelengths, "
          f"{bake['threads']} threads; the median of {repeat} bakes, each against its own kernel rates")
    print(f"  wall {bake['seconds']:.2f} s, floor {floor:.2f} s, measured/floor = {ratio:.2f}, "
          f"peak {peak_mb:.0f} MB{targets}")
    if repeat > 1:
        print("  all bakes (wall / floor): " + ", ".join(f"{b['seconds']:.2f} / {f:.2f} s = {r:.2f}"
                                                          for r, b, _, f in runs))
    if "steal" in bake:
        print("  CPU time taken by the hypervisor during the bakes: "
              + ", ".join(f"{100 * b['steal']:.0f} %" for b in bakes))
    print(f"  {bake['nodes']} Chebyshev nodes + 2 checks → {bake['ffts']} FFTs of {size}², "
          f"{bake['window_macs'] / 1e9:.1f} G window multiply-adds")
    print(f"  floor = FFT {bake['fft_points'] / rates['fft_points_per_s']:.2f} s "
          f"({rates['fft_points_per_s'] / 1e9:.2f} G points/s) "
          f"+ phasor {bake['phasors'] / rates['phasor_per_s']:.2f} s "
          f"({rates['phasor_per_s'] / 1e9:.2f} G/s) + window {bake['window_macs'] / rates['window_macs_per_s']:.2f} s "
          f"({rates['window_macs_per_s'] / 1e9:.1f} G multiply-adds/s)")


def main() -> None:
    print(f"machine: {os.cpu_count()} cores")
    report_bake("512", " (targets: wall ≤ 15 s, peak ≤ 2048 MB, measured/floor ≤ 1.3)", repeat=3)
    ref = _in_subprocess("reference")
    print(f"Method BR, 10 000 pairs on a 100² field: {ref['seconds']:.1f} s (target ≤ 10 s)")
    if "--large" in sys.argv:
        report_bake("4096", "", repeat=1)


if __name__ == "__main__":
    if len(sys.argv) >= 3 and sys.argv[1] == "--measure":
        kind, args = sys.argv[2], sys.argv[3:]
        print(json.dumps({"bake": measure_bake, "throughputs": measure_throughputs,
                          "reference": measure_reference, "field": write_field}[kind](*args)))
    else:
        main()
