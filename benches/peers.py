#!/usr/bin/env python3
"""fixedpipe's ops against real peers on the same images and kernels (docs/performance.md).

    python3 benches/peers.py              # runs `cargo bench --bench performance -- ops/`, then the peers
    python3 benches/peers.py --no-cargo   # peers only, against the last criterion results

Installs OpenCV (opencv-python-headless) and Pillow into target/peers-venv with pip (PyPI) the first
time, then re-runs itself there. Every peer works on a 512x512 RGBA 8-bit image of uniform noise with
the kernels benches/performance.rs gives the VM: box filters 3x3, 7x7, 15x15 with replicated borders,
a 256-entry table per channel, a 4x4 colour matrix. The fixedpipe figures are criterion medians
(target/criterion/ops/gl8/<op>/new/estimates.json); the peers' are medians of --runs timed calls.
Ratios > 1 mean fixedpipe is slower.
"""
import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
VENV = ROOT / "target" / "peers-venv"
SIDE = 512


def ensure_venv():
    """Re-executes this script inside a venv that has the peers installed."""
    if os.environ.get("FIXEDPIPE_PEERS_VENV") == "1":
        return
    py = VENV / "bin" / "python"
    if not py.exists():
        print(f"== creating {VENV} and installing opencv-python-headless, pillow, numpy", flush=True)
        subprocess.check_call([sys.executable, "-m", "venv", str(VENV)])
        subprocess.check_call([str(py), "-m", "pip", "install", "-q", "--upgrade", "pip"])
        subprocess.check_call(
            [str(py), "-m", "pip", "install", "-q", "opencv-python-headless", "pillow", "numpy"]
        )
    env = dict(os.environ, FIXEDPIPE_PEERS_VENV="1")
    os.execve(str(py), [str(py), __file__, *sys.argv[1:]], env)


def median_time(f, runs):
    f()  # warm up
    samples = []
    for _ in range(runs):
        t = time.perf_counter()
        f()
        samples.append(time.perf_counter() - t)
    return statistics.median(samples)


def criterion_median(profile, op):
    p = ROOT / "target" / "criterion" / "ops" / profile / op / "new" / "estimates.json"
    if not p.exists():
        return None
    return json.loads(p.read_text())["median"]["point_estimate"] * 1e-9


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--no-cargo", action="store_true", help="do not run cargo bench first")
    ap.add_argument("--runs", type=int, default=30)
    ap.add_argument("--json", type=Path, help="also write the table as JSON")
    args = ap.parse_args()
    ensure_venv()
    if not args.no_cargo:
        subprocess.check_call(
            ["cargo", "bench", "--bench", "performance", "--", "ops/|memcpy/"], cwd=ROOT
        )

    import cv2
    import numpy as np
    from PIL import Image, ImageFilter

    rng = np.random.default_rng(1)
    rgba = rng.integers(0, 256, size=(SIDE, SIDE, 4), dtype=np.uint8)
    pil_rgba = Image.fromarray(rgba, "RGBA")
    pil_rgb = Image.fromarray(np.ascontiguousarray(rgba[:, :, :3]), "RGB")
    x = np.arange(256) / 255.0
    lut = np.stack([x * x, np.sqrt(x), 1 - x, x], axis=-1)  # the table benches/performance.rs uses
    lut8 = np.round(lut * 255).astype(np.uint8).reshape(256, 1, 4)
    matrix = np.array(
        [[0.299, 0.587, 0.114, 0], [0.5, -0.4, -0.1, 0.5], [-0.2, -0.3, 0.5, 0.5], [0, 0, 0, 1]],
        dtype=np.float32,
    )
    # cv2.transform has no bias column for 4 channels in, 4 out with offsets: use the 4x5 form.
    matrix5 = np.hstack([matrix[:, :3], np.zeros((4, 1), np.float32), matrix[:, 3:] * 255])

    # Pillow's 12-tuple: R' = a R + b G + c B + d (d in 0..255 units), for R', G', B'.
    pil_matrix = tuple(
        float(v) for r in range(3) for v in (*matrix[r, :3], matrix[r, 3] * 255)
    )

    def box(n):
        return np.full((n, n), 1.0 / (n * n), dtype=np.float32)

    peers = {
        "conv3x3": {
            "OpenCV filter2D": lambda: cv2.filter2D(rgba, -1, box(3), borderType=cv2.BORDER_REPLICATE),
            # Pillow's Kernel filter takes 3x3 or 5x5 kernels and RGB(A) images.
            "Pillow Kernel": lambda: pil_rgba.filter(ImageFilter.Kernel((3, 3), [1] * 9, scale=9)),
        },
        "conv7x7": {
            "OpenCV filter2D": lambda: cv2.filter2D(rgba, -1, box(7), borderType=cv2.BORDER_REPLICATE),
            "Pillow BoxBlur(3)": lambda: pil_rgba.filter(ImageFilter.BoxBlur(3)),
        },
        "conv15x15": {
            "OpenCV filter2D": lambda: cv2.filter2D(rgba, -1, box(15), borderType=cv2.BORDER_REPLICATE),
            "Pillow BoxBlur(7)": lambda: pil_rgba.filter(ImageFilter.BoxBlur(7)),
        },
        "separable15x15": {
            "OpenCV sepFilter2D": lambda: cv2.sepFilter2D(
                rgba, -1, box(15)[0] * 15, box(15)[0] * 15, borderType=cv2.BORDER_REPLICATE
            ),
        },
        "color_table": {
            "OpenCV LUT": lambda: cv2.LUT(rgba, lut8),
            "Pillow point": lambda: pil_rgba.point(list(lut8[:, 0, :].T.reshape(-1))),
        },
        "color_matrix": {
            "OpenCV transform": lambda: cv2.transform(rgba, matrix5),
            # Pillow converts with a 3x4 matrix on RGB only.
            "Pillow convert(matrix), RGB": lambda: pil_rgb.convert("RGB", matrix=pil_matrix),
        },
        "scale_bias": {
            "OpenCV convertScaleAbs": lambda: cv2.convertScaleAbs(rgba, alpha=0.9, beta=12),
            "Pillow point(lambda)": lambda: pil_rgba.point(lambda v: v * 0.9 + 12),
        },
        "blend": {
            "OpenCV addWeighted": lambda: cv2.addWeighted(rgba, 0.5, rgba, 0.5, 0),
            "Pillow alpha_composite": lambda: Image.alpha_composite(pil_rgba, pil_rgba),
        },
        "draw": {
            "numpy copy": lambda: rgba.copy(),
        },
    }
    print(f"\nOpenCV {cv2.__version__} ({cv2.getNumThreads()} threads), Pillow {Image.__version__}, "
          f"numpy {np.__version__}; {SIDE}x{SIDE} RGBA8, median of {args.runs}\n")
    rows = []
    print("| op | fixedpipe gl8 | fixedpipe f32 | peer | peer time | gl8 / peer |")
    print("|---|---:|---:|---|---:|---:|")
    for op, ps in peers.items():
        ours = criterion_median("gl8", op)
        ours32 = criterion_median("f32", op)
        for name, f in ps.items():
            t = median_time(f, args.runs)
            ratio = ours / t if ours else None
            rows.append({"op": op, "gl8_s": ours, "f32_s": ours32, "peer": name, "peer_s": t,
                         "ratio_gl8": ratio})
            fmt = lambda v: f"{v * 1e3:.2f} ms" if v is not None else "—"
            print(f"| {op} | {fmt(ours)} | {fmt(ours32)} | {name} | {fmt(t)} | "
                  f"{ratio:.1f}× |" if ratio else f"| {op} | — | — | {name} | {fmt(t)} | — |")
    m8 = (ROOT / "target/criterion/memcpy/rgba8_512/new/estimates.json")
    if m8.exists():
        mc = json.loads(m8.read_text())["median"]["point_estimate"] * 1e-9
        print(f"\nmemcpy of the RGBA8 bytes (criterion): {mc * 1e3:.3f} ms")
        for op in ["draw", "scale_bias", "color_table", "color_matrix", "blend", "pixel_texture_2d"]:
            ours = criterion_median("gl8", op)
            if ours:
                print(f"  {op}: {100 * mc / ours:.1f}% of memcpy throughput")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
