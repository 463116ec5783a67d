//! `cloudscape bench` as Markdown tables.

use cloudscape::bench::BenchReport;

/// The report as Markdown tables (what `cloudscape bench` prints).
pub fn markdown(r: &BenchReport) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "## Still frame, {} × {}, {} threads ({})\n",
        r.width, r.height, r.threads, r.machine
    );
    let _ = writeln!(
        s,
        "| integrator | total ms (min–max) | light | terrain | sky | clouds | far clouds | composite | density samples/px | light samples/px | rel. RMSE | over cloud pixels | PSNR dB |"
    );
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    for x in &r.still {
        let _ = writeln!(
            s,
            "| {} | {:.0} ({:.0}–{:.0}) | {:.0} | {:.1} | {:.1} | {:.0} | {:.0} | {:.1} | {:.1} | {:.1} | {:.2} % | {:.2} % | {:.1} |",
            x.name,
            x.total_ms.median,
            x.total_ms.min,
            x.total_ms.max,
            x.light_ms.median,
            x.terrain_ms.median,
            x.sky_ms.median,
            x.clouds_ms.median,
            x.horizon_ms.median,
            x.composite_ms.median,
            x.density_samples_per_pixel,
            x.light_samples_per_pixel,
            100.0 * x.error.rel_rmse,
            100.0 * x.cloud_error.cloud_rel_rmse,
            x.error.psnr_db
        );
    }
    let _ = writeln!(
        s,
        "\nspeedup over the design's method: {:.1}× per frame, {:.1}× in the cloud pass (clouds + light). \
         Reference: {:.1} s; the orbit checks' reference (steps ×{:.0}) differs from it by {:.4} % rel. RMSE.\n",
        r.speedup,
        r.cloud_speedup,
        r.reference_ms / 1e3,
        1.0 / r.check_refinement.max(1e-3),
        100.0 * r.check_reference_error
    );
    let a = &r.antialias;
    let _ = writeln!(
        s,
        "## Anti-aliasing (`render.antialias`), {} × {}\n\nAgainst the same scene with `render.antialias = false` at 4 × the width and height, box-filtered 4 × 4 ({:.1} s):\n\n| frame | ms (min–max) | rel. RMSE | every pixel marched (`adaptive_tolerance = 0`) |\n|---|---|---|---|\n| anti-aliased ({} edge pixels, pass {:.1} ms) | {:.0} ({:.0}–{:.0}) | {:.2} % | {:.2} % |\n| pixel centres | {:.0} ({:.0}–{:.0}) | {:.2} % | {:.2} % |\n\naa_cost {:.2}× (medians, alternated); aa_error {:.2} %.\n",
        r.width,
        r.height,
        a.reference_ms / 1e3,
        a.edge_pixels,
        a.antialias_pass_ms.median,
        a.aa_ms.median,
        a.aa_ms.min,
        a.aa_ms.max,
        100.0 * a.aa_error,
        100.0 * a.aa_error_refined,
        a.no_aa_ms.median,
        a.no_aa_ms.min,
        a.no_aa_ms.max,
        100.0 * a.no_aa_error,
        100.0 * a.no_aa_error_refined,
        a.aa_cost,
        100.0 * a.aa_error
    );
    let pct = |x: Option<f64>| x.map_or("—".to_string(), |x| format!("{:.2} %", 100.0 * x));
    let ratio = |e: Option<f64>, m: f64| {
        e.filter(|_| m > 0.0)
            .map_or("—".to_string(), |e| format!("{:.2}", e / m))
    };
    let _ = writeln!(
        s,
        "## Error estimates (`error_estimate`, `cloud_error_estimate`)\n\nEach full-quality frame's own estimate from its probe pixels beside its error measured against the reference (previews carry none).\n\n| frame | estimate | measured | ratio | over cloud pixels: estimate | measured | ratio |\n|---|---|---|---|---|---|---|"
    );
    for p in &r.error_estimates {
        let _ = writeln!(
            s,
            "| {} | {} | {:.2} % | {} | {} | {:.2} % | {} |",
            p.frame,
            pct(p.estimate),
            100.0 * p.measured,
            ratio(p.estimate, p.measured),
            pct(p.cloud_estimate),
            100.0 * p.cloud_measured,
            ratio(p.cloud_estimate, p.cloud_measured)
        );
    }
    let _ = writeln!(s);
    let i = &r.interactive;
    let _ = writeln!(
        s,
        "## Interactive orbit: {} frames, {}°/frame, {:.3} s of wind/frame, preview {} × {} shown at {} × {}\n",
        i.frames,
        i.deg_per_frame,
        i.seconds_per_frame,
        i.preview_width,
        i.preview_height,
        r.width,
        r.height
    );
    let _ = writeln!(
        s,
        "| path | frame ms median | p95 | min–max | error mean | error max | cloud-pixel error mean | max | pixels reprojected | sun grid shifted, not rebuilt |\n|---|---|---|---|---|---|---|---|---|---|"
    );
    for (name, i) in [
        ("viewer (temporal reuse on)", &r.interactive),
        ("temporal reuse off", &r.interactive_without_temporal_reuse),
    ] {
        let errors: Vec<f64> = i.checks.iter().map(|c| c.1).collect();
        let mean = errors.iter().sum::<f64>() / errors.len().max(1) as f64;
        let max = errors.iter().copied().fold(0.0, f64::max);
        let cloud_mean = i.cloud_errors.iter().sum::<f64>() / i.cloud_errors.len().max(1) as f64;
        let cloud_max = i.cloud_errors.iter().copied().fold(0.0, f64::max);
        let _ = writeln!(
            s,
            "| {} | {:.1} | {:.1} | {:.1}–{:.1} | {:.2} % | {:.2} % | {:.2} % | {:.2} % | {:.0} % | {} of {} frames |",
            name,
            i.frame_ms.median,
            i.frame_ms_p95,
            i.frame_ms.min,
            i.frame_ms.max,
            100.0 * mean,
            100.0 * max,
            100.0 * cloud_mean,
            100.0 * cloud_max,
            100.0 * i.reprojected_share,
            i.drifted_sun_grids,
            i.frames
        );
    }
    let _ = writeln!(
        s,
        "\nmedian pass times per frame (ms):\n\n| path | setup | sun-depth grid | terrain | sky | clouds | far clouds | tone map |\n|---|---|---|---|---|---|---|---|"
    );
    for (name, i) in [
        ("viewer (temporal reuse on)", &r.interactive),
        ("temporal reuse off", &r.interactive_without_temporal_reuse),
    ] {
        let p = &i.pass_ms;
        let _ = writeln!(
            s,
            "| {} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} |",
            name, p.setup, p.light, p.terrain, p.sky, p.clouds, p.far_clouds, p.tonemap
        );
    }
    let _ = writeln!(
        s,
        "\ntemporal reuse: {:.2}× faster median frame\n",
        r.interactive_without_temporal_reuse.frame_ms.median
            / r.interactive.frame_ms.median.max(1e-9)
    );
    if let Some(a) = &r.animation {
        let _ = writeln!(
            s,
            "## Animation: {} frames at {} fps (`render --frames`)\n\n| | ms per frame (min–max) |\n|---|---|\n| in order, through one render manager | {:.0} ({:.0}–{:.0}) |\n| the first of them (builds every cache) | {:.0} |\n| each alone, a fresh render manager (first, middle, last) | {:.0} ({:.0}–{:.0}) |\n\n{} frames cost {:.1} s in order, {:.1}× less than one `render` each.\n",
            a.frames,
            a.fps,
            a.frame_ms.median,
            a.frame_ms.min,
            a.frame_ms.max,
            a.first_frame_ms,
            a.alone_frame_ms.median,
            a.alone_frame_ms.min,
            a.alone_frame_ms.max,
            a.frames,
            a.total_ms / 1e3,
            a.alone_frame_ms.median * f64::from(a.frames) / a.total_ms.max(1e-9)
        );
    }
    if !r.scaling.is_empty() {
        let _ = writeln!(
            s,
            "## Scaling\n\n| integrator | size | threads | total ms | clouds ms | cloud pass ms (clouds + light) | ns per pixel·thread |\n|---|---|---|---|---|---|---|"
        );
        for x in &r.scaling {
            let _ = writeln!(
                s,
                "| {} | {} × {} | {} | {:.0} | {:.0} | {:.1} | {:.0} |",
                x.integrator,
                x.width,
                x.height,
                x.threads,
                x.total_ms,
                x.clouds_ms,
                x.cloud_pass_ms,
                x.ns_per_pixel_thread
            );
        }
        let _ = writeln!(s);
        // The ratios at each size both integrators ran at, with the most threads.
        for x in r.scaling.iter().filter(|x| x.integrator == "seed") {
            let fast = r.scaling.iter().find(|y| {
                y.integrator != "seed"
                    && (y.width, y.height, y.threads) == (x.width, x.height, x.threads)
            });
            if let Some(y) =
                fast.filter(|_| Some(x.threads) == r.scaling.iter().map(|z| z.threads).max())
            {
                let _ = writeln!(
                    s,
                    "{} × {}, {} threads: {} {:.1}× faster per frame, {:.1}× in the cloud pass (three frames each, not alternated)",
                    x.width,
                    x.height,
                    x.threads,
                    y.integrator,
                    x.total_ms / y.total_ms.max(1e-9),
                    x.cloud_pass_ms / y.cloud_pass_ms.max(1e-9)
                );
            }
        }
        let _ = writeln!(s);
    }
    if !r.skips.is_empty() {
        let _ = writeln!(
            s,
            "## Skips and caches (ms, medians)\n\n| scene | frame | skips off | saved by skips | camera move | terrain colour | setup (once) | view rays on / off | density samples on / off |\n|---|---|---|---|---|---|---|---|---|"
        );
        for x in &r.skips {
            let _ = writeln!(
                s,
                "| {} | {:.0} | {:.0} | {:.0} ({:.1}×) | {:.0} | {:.0} | {:.0} | {} / {} | {} / {} |",
                x.scene,
                x.frame_ms,
                x.no_skip_ms,
                x.no_skip_ms - x.frame_ms,
                x.no_skip_ms / x.frame_ms.max(1e-9),
                x.camera_move_ms,
                x.terrain_colour_ms,
                x.setup_ms,
                x.view_rays,
                x.view_rays_no_skip,
                x.density_samples,
                x.density_samples_no_skip
            );
        }
        let _ = writeln!(s);
    }
    if let Some(m) = r.default_render_peak_rss_mib {
        let _ = writeln!(
            s,
            "peak resident memory of a fresh renderer's frame, cold then warm: {m:.0} MiB"
        );
    }
    if let Some(b) = &r.budgets {
        let _ = writeln!(
            s,
            "\n## The landscape's budgets (sections `patch` and `horizon` below)\n\n| | measured | budget | met |\n|---|---|---|---|"
        );
        for (name, value, budget, met) in b.rows() {
            let _ = writeln!(
                s,
                "| {name} | {value:.1} | {budget:.0} | {} |",
                if met { "yes" } else { "no" }
            );
        }
    }
    for (name, section, what, own) in [
        (
            "patch",
            &r.patch,
            "the 12 km patch (`terrain.lod` and `clouds.horizon` off)",
            "the 12 km patch",
        ),
        (
            "horizon",
            &r.horizon,
            "the `horizon` preset (terrain and clouds to the horizon)",
            "a scene with terrain and clouds to the horizon",
        ),
    ] {
        let Some(x) = section else { continue };
        if x.repeats_top_level {
            let _ = writeln!(
                s,
                "\nSection `{name}`: the bench's own scene is {own}, so the section repeats the numbers above."
            );
            continue;
        }
        let _ = writeln!(
            s,
            "\n## Section `{name}`: {what}\n\n{}",
            markdown(x)
                .replace("\n## ", "\n### ")
                .replacen("## ", "### ", 1)
                .replace("bench time:", "section time:")
        );
    }
    let _ = writeln!(s, "bench time: {:.0} s", r.bench_seconds);
    s
}
