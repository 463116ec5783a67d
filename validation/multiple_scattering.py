#!/usr/bin/env python3
"""The default integrator's multiple scattering against the converged `path` integrator.

Each scene renders in the physical mode with every scattering order (black sky, no terrain, no
ambient, no powder term): `path` twice with independent sample seeds (`render.sample_seed` 1
and 2), and the default `fast` with `clouds.multiscatter = true` (the scattered-light grid).
`reference` and `fast` with `clouds.multiscatter = false` give single scattering, so the error
of the multiply scattered part alone is reported too. Errors are the relative RMSE over cloud
pixels (where `path` shows cloud), with `path`'s own noise removed: its per-pixel variance,
estimated from the two renders, is subtracted from the mean squared difference. The cores are
the darkest quarter of the cloud pixels.

Usage: python3 validation/multiple_scattering.py [--cloudscape BIN] [--spp N] [--out DIR]
         [--photons N ...] [--width W --height H]
Needs numpy and OpenEXR (`pip install numpy OpenEXR`). Writes DIR/results.json and prints the
Markdown table of docs/validation-multiple-scattering.md.
"""

import argparse
import json
import os
import subprocess
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCENES = [
    ("default scene", []),
    ("overcast preset", ["--scene", f"{ROOT}/assets/scenes/overcast.toml"]),
    ("sunset preset", ["--scene", f"{ROOT}/assets/scenes/sunset.toml"]),
    ("towering preset (backlit)", ["--scene", f"{ROOT}/assets/scenes/towering.toml"]),
    ("low sun in front, g = 0.8",
     ["--set", "sun.azimuth_deg=210", "--set", "sun.zenith_deg=78", "--set", "clouds.phase_g=0.8"]),
    ("backlit view, low camera",
     ["--set", "camera.pitch_deg=3", "--set", "camera.distance=9000", "--set", "sun.zenith_deg=75",
      "--set", "sun.azimuth_deg=200"]),
]
PHYSICAL = ["--set", "sky.model=black", "--set", "clouds.ambient=0", "--set",
            "terrain.enabled=false", "--set", "clouds.powder=false"]


def load_exr(path):
    import OpenEXR
    f = OpenEXR.File(path)
    return np.asarray(f.parts[0].channels["RGB"].pixels, dtype=np.float64)


def render(args, base, out, extra):
    cmd = [args.cloudscape, "render"] + base + PHYSICAL + [
        "--width", str(args.width), "--height", str(args.height)] + extra + [
        "--out", out, "--stats", out + ".json"]
    subprocess.run(cmd, check=True, capture_output=True)
    with open(out + ".json") as f:
        return load_exr(out), json.load(f)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--cloudscape", default=f"{ROOT}/target/release/cloudscape")
    ap.add_argument("--spp", type=int, default=1024)
    ap.add_argument("--width", type=int, default=192)
    ap.add_argument("--height", type=int, default=108)
    ap.add_argument("--photons", type=int, nargs="+", default=[200_000, 800_000])
    ap.add_argument("--out", default=f"{ROOT}/target/multiple-scattering")
    args = ap.parse_args()
    os.makedirs(args.out, exist_ok=True)
    results = []
    for k, (name, base) in enumerate(SCENES):
        d = os.path.join(args.out, f"scene{k}")
        os.makedirs(d, exist_ok=True)
        paths = []
        path_s = 0.0
        for seed in (1, 2):
            exr = os.path.join(d, f"path_{seed}.exr")
            if not os.path.exists(exr):
                img, st = render(args, base, exr, [
                    "--set", "render.integrator=path", "--set", f"render.spp={args.spp}",
                    "--set", f"render.sample_seed={seed}"])
                path_s += st["total_ms"] / 1e3
            paths.append(load_exr(exr))
        p = 0.5 * (paths[0] + paths[1])
        y = p.mean(axis=2)
        cloud = y > 1e-3 * y.max()
        core = cloud & (y <= np.quantile(y[cloud], 0.25))
        m3 = np.repeat(cloud[:, :, None], 3, axis=2)
        mean = p[m3].mean()
        noise_var = (((paths[0] - paths[1]) / 2)[m3] ** 2).mean()
        ss_ref, _ = render(args, base, os.path.join(d, "reference_single.exr"), [
            "--set", "render.integrator=reference", "--set", "clouds.multiscatter=false"])
        ss_fast, _ = render(args, base, os.path.join(d, "fast_single.exr"), [
            "--set", "clouds.multiscatter=false"])

        def err(a, b, var=0.0):
            return float(np.sqrt(max(((a - b)[m3] ** 2).mean() - var, 0.0)) / mean)

        row = {
            "scene": name,
            "cloud_pixels": int(cloud.sum()),
            "path_noise": float(np.sqrt(noise_var) / mean),
            "path_spp": 2 * args.spp,
            "multiple_share": float((p - ss_ref)[m3].mean() / mean),
            "single_fast_vs_reference": err(ss_fast, ss_ref),
            "default": [],
        }
        for photons in args.photons:
            f, st = render(args, base, os.path.join(d, f"fast_{photons}.exr"), [
                "--set", f"clouds.multiscatter_photons={photons}"])
            fy = f.mean(axis=2)
            row["default"].append({
                "photons": photons,
                "cloud_rel_rmse": err(f, p, noise_var),
                "multiple_rel_rmse": err(f - ss_fast, p - ss_ref, noise_var),
                "mean_ratio": float(fy[cloud].mean() / y[cloud].mean()),
                "core_ratio": float(fy[core].mean() / y[core].mean()),
                "light_ms": st["light_ms"],
                "clouds_ms": st["clouds_ms"],
            })
        results.append(row)
        print(json.dumps(row), file=sys.stderr, flush=True)
    with open(os.path.join(args.out, "results.json"), "w") as f:
        json.dump(results, f, indent=1)
    cols = " | ".join(f"{n:,} photons: error · mean · cores · light ms" for n in args.photons)
    print(f"| scene | cloud pixels | multiply scattered share | `path` noise ({2 * args.spp} spp) "
          f"| single scattering `fast` vs `reference` | {cols} |")
    print("|---|---|---|---|---|" + "---|" * len(args.photons))
    worst = {n: 0.0 for n in args.photons}
    for r in results:
        cells = []
        for d in r["default"]:
            worst[d["photons"]] = max(worst[d["photons"]], d["cloud_rel_rmse"])
            cells.append(f"**{100 * d['cloud_rel_rmse']:.1f} %** · ×{d['mean_ratio']:.3f} · "
                         f"×{d['core_ratio']:.3f} · {d['light_ms']:.0f}")
        print(f"| {r['scene']} | {r['cloud_pixels']} | {100 * r['multiple_share']:.0f} % | "
              f"{100 * r['path_noise']:.1f} % | {100 * r['single_fast_vs_reference']:.1f} % | "
              + " | ".join(cells) + " |")
    print()
    for n, w in worst.items():
        print(f"Worst error with {n:,} photons: {100 * w:.1f} % (bound 10 %): "
              f"{'PASS' if w <= 0.10 else 'FAIL'}")


if __name__ == "__main__":
    main()
