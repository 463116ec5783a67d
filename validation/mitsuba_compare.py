#!/usr/bin/env python3
"""Validate cloudscape against Mitsuba 3 on the same density grid.

For each scene: `cloudscape export-volume` writes the cloud layer's sigma_t grid (density.vol)
and the camera and light (scene.json); cloudscape renders that grid (`clouds.shape = "grid"`) in
the physical mode with its `reference` and default `fast` integrators; Mitsuba 3 renders the same
grid with `volpath` (single scattering: max_depth = 2; and multiple scattering: max_depth = 64)
in its `scalar_rgb` variant. We report the relative RMSE of linear radiance over the frame, and
Mitsuba's own noise (two independent renders).

Usage:  python3 validation/mitsuba_compare.py [--cloudscape PATH] [--out DIR]
                                                     [--spp N] [--width W --height H]
Needs:  pip install mitsuba numpy   (writes DIR/results.md and DIR/results.json)
"""

import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np

PHYSICAL = [
    "sky.model=black",
    "clouds.ambient=0",
    "clouds.multiscatter=false",
    "clouds.powder=false",
    "terrain.enabled=false",
]

# name, cloudscape overrides (before export), description, Mitsuba spp factor (noise < 0.5 %)
SCENES = [
    (
        "uniform box",
        ["clouds.shape=uniform", "clouds.density=0.0005", "clouds.extent=4000",
         "clouds.thickness=1000", "camera.distance=9000", "camera.pivot=[0,2000,0]"],
        "homogeneous box σt = 5e-4 /m, 4 × 1 × 4 km, sun at azimuth 120°, zenith 45°",
        1,
    ),
    (
        "default clouds, sun behind the camera",
        ["sun.azimuth_deg=30", "sun.zenith_deg=40"],
        "the default cumulus (time 0), sun behind the camera",
        1,
    ),
    (
        "clouds toward a low sun, g = 0.8",
        ["sun.azimuth_deg=210", "sun.zenith_deg=78", "clouds.phase_g=0.8", "camera.pitch_deg=12"],
        "the default cumulus looking toward a sun 12° above the horizon, g = 0.8",
        2,
    ),
]


def run(cmd):
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        sys.exit(f"failed: {' '.join(cmd)}\n{r.stderr}")
    return r


def sets(overrides):
    out = []
    for o in overrides:
        out += ["--set", o]
    return out


def load_exr(mi, path):
    return np.array(mi.Bitmap(path), dtype=np.float64)[..., :3]


def box_down(img, k):
    """Averages k×k blocks: k² pixel-centre samples per output pixel = the box footprint."""
    h, w = img.shape[0] // k, img.shape[1] // k
    return img[: h * k, : w * k].reshape(h, k, w, k, 3).mean(axis=(1, 3))


def rel_rmse(a, ref):
    return float(np.sqrt(np.sum((a - ref) ** 2) / max(np.sum(ref ** 2), 1e-300)))


def mitsuba_scene(mi, view, vol_path, spp, max_depth, seed):
    T = mi.ScalarTransform4f
    bmin, bmax = np.array(view["bbox_min"]), np.array(view["bbox_max"])
    size, centre = bmax - bmin, 0.5 * (bmin + bmax)
    medium = {
        "type": "heterogeneous",
        "albedo": float(view["albedo"]),
        "scale": float(view["sigma_t_scale"]),
        "sigma_t": {
            "type": "gridvolume",
            "filename": vol_path,
            "filter_type": "trilinear",
            "to_world": T().translate(bmin.tolist()).scale(size.tolist()),
        },
        "phase": {"type": "hg", "g": float(view["g"])},
    }
    return mi.load_dict({
        "type": "scene",
        "integrator": {"type": "volpath", "max_depth": max_depth},
        "sensor": {
            "type": "perspective",
            "fov": float(view["fov_y_deg"]),
            "fov_axis": "y",
            # Our camera sits 16 km from the clouds: beyond Mitsuba's default far clip (10 km).
            "near_clip": 1.0,
            "far_clip": 1.0e7,
            "to_world": T().look_at(origin=view["origin"], target=view["target"], up=view["up"]),
            "sampler": {"type": "independent", "sample_count": spp, "seed": seed},
            "film": {
                "type": "hdrfilm",
                "width": view["width"],
                "height": view["height"],
                "rfilter": {"type": "box"},
                "pixel_format": "rgb",
            },
        },
        "sun": {
            "type": "directional",
            "direction": (-np.array(view["sun_dir_to_light"])).tolist(),
            "irradiance": {"type": "rgb", "value": view["sun_irradiance"]},
        },
        "clouds": {
            "type": "cube",
            "to_world": T().translate(centre.tolist()).scale((0.5 * size).tolist()),
            "bsdf": {"type": "null"},
            "interior": medium,
        },
    })


def mitsuba_render(mi, view, vol_path, spp, max_depth, seed):
    scene = mitsuba_scene(mi, view, vol_path, spp, max_depth, seed)
    img = mi.render(scene, seed=seed, spp=spp)
    return np.array(img, dtype=np.float64)[..., :3]


DOC_METHOD = """\
Each scene's cloud layer is exported by `cloudscape export-volume` as a σt grid (`density.vol`)
with its camera and light (`scene.json`); cloudscape renders that grid (`clouds.shape = "grid"`)
with its `reference` and `fast` integrators, and Mitsuba 3 renders it with `volpath`
(`scalar_rgb`; a directional emitter of the same irradiance, a `heterogeneous` medium on the same
grid with the same albedo and Henyey–Greenstein g inside a null-BSDF cube; the far clip raised
above the camera's distance), in the physical mode (black sky, no ambient, no
multiple-scattering approximation, no terrain). Single scattering is Mitsuba at `max_depth = 2`;
all orders are `max_depth = 64`. Mitsuba integrates each pixel's footprint (box filter); we
average 16 × 16 pixel centres per pixel. Mitsuba's noise is measured from two independent
renders. Errors are the relative RMSE of linear radiance over the frame.
"""


def write_doc(args, table):
    """The validation page: how it was made, the command, the table."""
    page = (
        "# Validation against Mitsuba 3\n\n"
        "Generated by `python3 validation/mitsuba_compare.py"
        + "".join(f" {a}" for a in sys.argv[1:])
        + f"` ({args.width} × {args.height} pixels, {args.res}³ grids, {args.spp} spp per "
        f"single-scattering render, {args.ms_spp} spp for all orders).\n\n"
        + DOC_METHOD + "\n" + table
    )
    os.makedirs(os.path.dirname(args.doc) or ".", exist_ok=True)
    tmp = args.doc + ".tmp"
    with open(tmp, "w") as f:
        f.write(page)
    os.replace(tmp, args.doc)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cloudscape", default="target/release/cloudscape")
    ap.add_argument("--out", default="target/validation")
    ap.add_argument("--doc", default="docs/validation.md",
                    help="the page to write with the method and the table ('' to skip)")
    ap.add_argument("--spp", type=int, default=32768, help="spp of each of the two single-scattering renders")
    ap.add_argument("--ms-spp", type=int, default=2048, help="spp of the multiple-scattering runs")
    ap.add_argument("--reuse", action="store_true",
                    help="reuse Mitsuba renders already in DIR (same settings), re-render only ours")
    ap.add_argument("--width", type=int, default=48)
    ap.add_argument("--height", type=int, default=36)
    ap.add_argument("--res", type=int, default=128, help="grid resolution per axis")
    ap.add_argument("--ms-ss", type=int, default=2,
                    help="supersampling of our multiple-scattering renders (their difference from "
                         "Mitsuba is tens of per cent; the footprint hardly matters)")
    ap.add_argument("--ss", type=int, default=16,
                    help="our renders: ss×ss pixel centres averaged per pixel (Mitsuba integrates "
                         "each pixel's footprint with a box filter)")
    args = ap.parse_args()

    import mitsuba as mi
    mi.set_variant("scalar_rgb")
    os.makedirs(args.out, exist_ok=True)
    size = ["--width", str(args.width), "--height", str(args.height)]
    fine = ["--width", str(args.width * args.ss), "--height", str(args.height * args.ss)]
    ms_fine = ["--width", str(args.width * args.ms_ss), "--height", str(args.height * args.ms_ss)]
    rows = []
    for k, (name, overrides, desc, spp_factor) in enumerate(SCENES):
        spp = args.spp * spp_factor
        d = os.path.join(args.out, f"scene{k}")
        run([args.cloudscape, "export-volume", "--out", d, "--res", str(args.res)]
            + size + sets(PHYSICAL + overrides))
        vol = os.path.join(d, "density.vol")
        view = json.load(open(os.path.join(d, "scene.json")))
        grid = PHYSICAL + overrides + ["clouds.shape=grid", f'clouds.grid="{os.path.abspath(vol)}"']
        ours = {}
        for integ in ["reference", "fast"]:
            exr = os.path.join(d, f"{integ}.exr")
            t = time.time()
            run([args.cloudscape, "render", "--out", exr] + fine
                + sets(grid + [f"render.integrator={integ}"]))
            ours[integ] = (box_down(load_exr(mi, exr), args.ss), time.time() - t)
        side = os.path.join(d, "mitsuba.json")
        key = {"spp": spp, "ms_spp": args.ms_spp, "width": args.width,
               "height": args.height, "res": args.res}
        cached = None
        if args.reuse and os.path.exists(side):
            meta = json.load(open(side))
            if meta.get("key") == key:
                cached = meta
        if cached:
            ss = load_exr(mi, os.path.join(d, "mitsuba_ss.exr"))
            noise, t_ss = cached["noise"], cached["seconds"]
        else:
            t = time.time()
            ss_a = mitsuba_render(mi, view, vol, spp, 2, 1)
            ss_b = mitsuba_render(mi, view, vol, spp, 2, 2)
            t_ss = (time.time() - t) / 2
            ss = 0.5 * (ss_a + ss_b)
            mi.Bitmap(ss.astype(np.float32)).write(os.path.join(d, "mitsuba_ss.exr"))
            # The noise of the average of two renders: half the difference's RMSE scale.
            noise = rel_rmse(ss_a, ss_b) / 2.0
        ref = ours["reference"][0]
        flipped = rel_rmse(ref[:, ::-1], ss)
        row = {
            "scene": name,
            "description": desc,
            "grid": f"{args.res}³",
            "size": f"{args.width}×{args.height}",
            "our_samples_per_pixel": args.ss * args.ss,
            "mitsuba_spp": 2 * spp,
            "mitsuba_noise": noise,
            "mitsuba_seconds": t_ss,
            "reference_vs_mitsuba": rel_rmse(ref, ss),
            "fast_vs_mitsuba": rel_rmse(ours["fast"][0], ss),
            "reference_seconds": ours["reference"][1],
            "fast_seconds": ours["fast"][1],
            "mirrored_check": flipped,
        }
        # Multiple scattering: Mitsuba's full volpath against our scattered-light grid.
        ms_over = [o for o in PHYSICAL if not o.startswith("clouds.multiscatter")]
        ms_grid = ms_over + overrides + ["clouds.multiscatter=true", "clouds.shape=grid",
                                         f'clouds.grid="{os.path.abspath(vol)}"']
        exr = os.path.join(d, "reference_ms.exr")
        run([args.cloudscape, "render", "--out", exr] + ms_fine
            + sets(ms_grid + ["render.integrator=reference"]))
        ours_ms = box_down(load_exr(mi, exr), args.ms_ss)
        if cached:
            ms = load_exr(mi, os.path.join(d, "mitsuba_ms.exr"))
        else:
            ms = mitsuba_render(mi, view, vol, args.ms_spp, 64, 3)
            mi.Bitmap(ms.astype(np.float32)).write(os.path.join(d, "mitsuba_ms.exr"))
            json.dump({"key": key, "noise": noise, "seconds": t_ss}, open(side, "w"))
        row["ms_reference_vs_mitsuba"] = rel_rmse(ours_ms, ms)
        row["ms_single_vs_mitsuba"] = rel_rmse(ref, ms)
        row["ms_mitsuba_spp"] = args.ms_spp
        row["ms_mean_ratio"] = float(ours_ms.mean() / max(ms.mean(), 1e-300))
        rows.append(row)
        print(json.dumps(row), flush=True)

    with open(os.path.join(args.out, "results.json"), "w") as f:
        json.dump(rows, f, indent=2)
    lines = [
        "| scene | grid, image | Mitsuba noise | `reference` vs Mitsuba | `fast` vs Mitsuba | multiple scattering: ours (octaves) vs Mitsuba max_depth 64 | single scattering vs Mitsuba max_depth 64 |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['scene']} | {r['grid']}, {r['size']} | {100 * r['mitsuba_noise']:.2f} % "
            f"({r['mitsuba_spp']} spp) | **{100 * r['reference_vs_mitsuba']:.2f} %** | "
            f"**{100 * r['fast_vs_mitsuba']:.2f} %** | {100 * r['ms_reference_vs_mitsuba']:.1f} % "
            f"(mean ×{r['ms_mean_ratio']:.2f}) | {100 * r['ms_single_vs_mitsuba']:.1f} % |"
        )
    md = "\n".join(lines) + "\n"
    worst = max(max(r["reference_vs_mitsuba"], r["fast_vs_mitsuba"]) for r in rows)
    noisy = max(r["mitsuba_noise"] for r in rows)
    ok = worst <= 0.02 and noisy < 0.005
    verdict = (f"worst single-scattering disagreement {100 * worst:.2f} % (bound 2 %), "
               f"Mitsuba noise ≤ {100 * noisy:.2f} % (bound 0.5 %): {'PASS' if ok else 'FAIL'}")
    open(os.path.join(args.out, "results.md"), "w").write(md + "\n" + verdict + "\n")
    print(md)
    if args.doc:
        write_doc(args, md + "\n" + verdict + "\n")
    print(verdict)
    sys.exit(0 if ok else 1)


if __name__ == "__main__":
    main()
