//! The study's files: `study.csv`, `study.md`, `study.json`, the error-against-time plot
//! (plotters) and the sample frames, each written atomically. The numbers come from
//! [`cloudscape::study`]; this module only lays them out.

use std::path::Path;

use cloudscape::Frame;
use cloudscape::output::{save_image, save_text, write_atomic};
use cloudscape::study::{StudyReport, pareto_front};

/// `study.csv`.
pub fn csv(r: &StudyReport) -> String {
    let mut s = String::from(
        "integrator,view_steps,light_steps,ms,rel_rmse,psnr,ms_min,ms_max,cloud_rel_rmse,max_abs,ssim,density_samples_per_pixel,pareto\n",
    );
    let front = pareto_front(&r.rows);
    for (i, x) in r.rows.iter().enumerate() {
        s.push_str(&format!(
            "{},{},{},{:.3},{:.6},{:.3},{:.3},{:.3},{:.6},{:.6},{:.5},{:.3},{}\n",
            x.integrator,
            x.view_steps,
            x.light_steps,
            x.ms,
            x.rel_rmse,
            x.psnr,
            x.ms_min,
            x.ms_max,
            x.cloud_rel_rmse,
            x.max_abs,
            x.ssim,
            x.density_samples_per_pixel,
            front.contains(&i)
        ));
    }
    s
}

/// `study.md`.
pub fn markdown(r: &StudyReport) -> String {
    let mut s = format!(
        "Study at {} × {}, {} threads, median of {} frames per setting. Reference: {:.1} s; its change when its step resolution doubles: {:.4} % rel. RMSE.\n\n",
        r.width,
        r.height,
        r.threads,
        r.repeats,
        r.reference_ms / 1e3,
        100.0 * r.reference_self_change
    );
    s.push_str("| integrator | view steps | light steps | ms (min–max) | rel. RMSE | clouds only | max error | PSNR dB | SSIM | density samples/px | Pareto |\n|---|---|---|---|---|---|---|---|---|---|---|\n");
    let front = pareto_front(&r.rows);
    for (i, x) in r.rows.iter().enumerate() {
        s.push_str(&format!(
            "| {} | {} | {} | {:.0} ({:.0}–{:.0}) | {:.2} % | {:.2} % | {:.3} | {:.1} | {:.4} | {:.1} | {} |\n",
            x.integrator,
            x.view_steps,
            x.light_steps,
            x.ms,
            x.ms_min,
            x.ms_max,
            100.0 * x.rel_rmse,
            100.0 * x.cloud_rel_rmse,
            x.max_abs,
            x.psnr,
            x.ssim,
            x.density_samples_per_pixel,
            if front.contains(&i) { "★" } else { "" }
        ));
    }
    s.push_str("\n| integrator | swept | observed order | time to the error of seed 240/8 |\n|---|---|---|---|\n");
    for c in &r.convergence {
        s.push_str(&format!(
            "| {} | {} | {:.2} | {} |\n",
            c.integrator,
            c.knob,
            c.order,
            c.ms_to_seed240_error
                .map_or("not reached".into(), |t| format!("{t:.0} ms"))
        ));
    }
    s.push_str(&format!(
        "\nseed 240/8 error: {:.2} % rel. RMSE.\n",
        100.0 * r.seed240_error
    ));
    if !r.scenes.is_empty() {
        s.push_str(
            "\n## Single scattering per scene (physical mode, `clouds.multiscatter = false`)\n\n\
             | scene | cloud pixels | default vs reference over cloud pixels | over the frame | default ms | reference s |\n|---|---|---|---|---|---|\n",
        );
        for x in &r.scenes {
            s.push_str(&format!(
                "| {} | {} | {:.2} % | {:.2} % | {:.0} | {:.1} |\n",
                x.scene,
                x.cloud_pixels,
                100.0 * x.cloud_rel_rmse,
                100.0 * x.rel_rmse,
                x.default_ms,
                x.reference_ms / 1e3
            ));
        }
        if let Some(w) = r
            .scenes
            .iter()
            .max_by(|a, b| a.cloud_rel_rmse.total_cmp(&b.cloud_rel_rmse))
        {
            s.push_str(&format!(
                "\nworst: {} at {:.2} % over cloud pixels.\n",
                w.scene,
                100.0 * w.cloud_rel_rmse
            ));
        }
    }
    if let Some(v) = &r.sky {
        s.push_str("\n## Sky (multiple scattering) against the brute-force reference\n\n");
        s.push_str(&cloudscape::sky::validation::markdown(v));
    }
    if let Some(m) = &r.multiple_scattering {
        s.push_str(&format!(
            "\n## Multiple scattering (physical mode: black sky, no terrain, no ambient)\n\n\
             Against `path` at {} spp ({:.1} s), over cloud pixels.\n\n\
             | integrator | spp | ms | rel. RMSE over cloud pixels | noise_rel |\n|---|---|---|---|---|\n",
            m.reference_spp,
            m.reference_ms / 1e3
        ));
        for p in &m.path {
            s.push_str(&format!(
                "| path | {} | {:.0} | {:.2} % | {} |\n",
                p.spp,
                p.ms,
                100.0 * p.cloud_rel_rmse,
                p.noise_rel
                    .map_or("—".into(), |n| format!("{:.3} %", 100.0 * n))
            ));
        }
        s.push_str(&format!(
            "| fast (default, clouds.multiscatter) | — | {:.0} | {:.2} % (mean ×{:.2}) | — |\n\n\
             path: observed order {:.2} (½ for Monte Carlo).\n",
            m.default_ms,
            100.0 * m.default_cloud_rel_rmse,
            m.default_mean_ratio,
            m.path_order
        ));
    }
    s
}

/// `multiple_scattering.png`: in the physical mode, `path`'s error against its converged
/// frame as time (and spp) grows, with the 1/√spp line, and the default integrator's error
/// against the same frame.
pub fn plot_multiple_scattering(
    m: &cloudscape::study::MultipleScatteringStudy,
    path: &Path,
) -> anyhow::Result<()> {
    use plotters::prelude::*;
    let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    let (w, h) = (1000u32, 700u32);
    let mut buf = vec![255u8; (w * h * 3) as usize];
    let e = |x: plotters::drawing::DrawingAreaErrorKind<_>| anyhow::anyhow!("{x}");
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(e)?;
        let pts: Vec<(f64, f64, u32)> = m
            .path
            .iter()
            .map(|p| (p.ms.max(1e-3), p.cloud_rel_rmse.max(1e-6), p.spp))
            .collect();
        let default = (m.default_ms.max(1e-3), m.default_cloud_rel_rmse.max(1e-6));
        let xs: Vec<f64> = pts.iter().map(|p| p.0).chain([default.0]).collect();
        let ys: Vec<f64> = pts.iter().map(|p| p.1).chain([default.1]).collect();
        let range = |v: &[f64]| {
            let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = v.iter().copied().fold(0.0, f64::max);
            (lo / 1.5)..(hi * 1.5)
        };
        let mut chart = ChartBuilder::on(&root)
            .caption(
                "Multiple scattering: error over cloud pixels against converged path",
                ("sans-serif", 24),
            )
            .margin(20)
            .x_label_area_size(50)
            .y_label_area_size(80)
            .build_cartesian_2d(range(&xs).log_scale(), range(&ys).log_scale())
            .map_err(e)?;
        chart
            .configure_mesh()
            .x_desc("frame time (ms)")
            .y_desc("relative RMSE over cloud pixels")
            .label_style(("sans-serif", 16))
            .x_label_formatter(&|v| format!("{v:.0}"))
            .y_label_formatter(&|v| format!("{:.1} %", 100.0 * v))
            .draw()
            .map_err(e)?;
        let blue = RGBColor(40, 90, 200);
        chart
            .draw_series(LineSeries::new(
                pts.iter().map(|p| (p.0, p.1)),
                blue.stroke_width(2),
            ))
            .map_err(e)?
            .label("path, labelled with spp")
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], blue.stroke_width(3)));
        chart
            .draw_series(
                pts.iter()
                    .map(|p| Circle::new((p.0, p.1), 4, blue.filled())),
            )
            .map_err(e)?;
        chart
            .draw_series(pts.iter().map(|p| {
                Text::new(
                    format!("{}", p.2),
                    (p.0, p.1),
                    ("sans-serif", 14).into_font(),
                )
            }))
            .map_err(e)?;
        if let Some(first) = pts.first() {
            // 1/√spp through the first point.
            let line: Vec<(f64, f64)> = pts
                .iter()
                .map(|p| (p.0, first.1 * (f64::from(first.2) / f64::from(p.2)).sqrt()))
                .collect();
            chart
                .draw_series(LineSeries::new(line, BLACK.stroke_width(1)))
                .map_err(e)?
                .label("1/√spp")
                .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BLACK.stroke_width(1)));
        }
        let red = RGBColor(200, 60, 40);
        chart
            .draw_series([Cross::new(default, 8, red.stroke_width(3))])
            .map_err(e)?
            .label("fast (default, clouds.multiscatter)")
            .legend(move |(x, y)| Cross::new((x + 10, y), 6, red.stroke_width(3)));
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 16))
            .position(SeriesLabelPosition::UpperRight)
            .draw()
            .map_err(e)?;
        root.present().map_err(e)?;
    }
    let img = image::RgbImage::from_raw(w, h, buf)
        .ok_or_else(|| anyhow::anyhow!("plot buffer has the wrong size"))?;
    write_atomic(path, |out| {
        img.write_to(out, image::ImageFormat::Png)?;
        Ok(())
    })?;
    Ok(())
}

static FONT: &[u8] = include_bytes!("../../../../assets/fonts/DejaVuSans.ttf");

/// `error_vs_time.png`: log–log error against time, one curve per integrator and sweep, the
/// Pareto front marked.
pub fn plot(r: &StudyReport, path: &Path) -> anyhow::Result<()> {
    use plotters::prelude::*;
    let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    let (w, h) = (1000u32, 700u32);
    let mut buf = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| anyhow::anyhow!("{e}"))?;
        let ms: Vec<f64> = r.rows.iter().map(|x| x.ms).collect();
        let err: Vec<f64> = r.rows.iter().map(|x| x.rel_rmse.max(1e-6)).collect();
        let range = |v: &[f64]| {
            let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = v.iter().copied().fold(0.0, f64::max);
            (lo / 1.5)..(hi * 1.5)
        };
        let mut chart = ChartBuilder::on(&root)
            .caption(
                format!(
                    "Error against frame time, {} × {}, {} threads",
                    r.width, r.height, r.threads
                ),
                ("sans-serif", 26),
            )
            .margin(20)
            .x_label_area_size(50)
            .y_label_area_size(80)
            .build_cartesian_2d(range(&ms).log_scale(), range(&err).log_scale())
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        chart
            .configure_mesh()
            .x_desc("frame time (ms, median)")
            .y_desc("relative RMSE vs reference")
            .label_style(("sans-serif", 16))
            .x_label_formatter(&|v| format!("{v:.0}"))
            .y_label_formatter(&|v| format!("{:.1} %", 100.0 * v))
            .draw()
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        let curves: [(&str, bool, RGBColor, &str); 3] = [
            (
                "seed",
                true,
                RGBColor(200, 60, 40),
                "seed (design), view steps 20–300",
            ),
            (
                "seed",
                false,
                RGBColor(230, 150, 40),
                "seed at 240 view steps, light steps 2–32",
            ),
            (
                "fast",
                true,
                RGBColor(40, 90, 200),
                "fast (default), view steps 8–256",
            ),
        ];
        for (name, view_sweep, color, label) in curves {
            let mut pts: Vec<(f64, f64, u32)> = r
                .rows
                .iter()
                .filter(|x| {
                    x.integrator == name
                        && if view_sweep {
                            x.light_steps == 8
                        } else {
                            x.view_steps == 240
                        }
                })
                .map(|x| {
                    (
                        x.ms,
                        x.rel_rmse.max(1e-6),
                        if view_sweep {
                            x.view_steps
                        } else {
                            x.light_steps
                        },
                    )
                })
                .collect();
            pts.sort_by_key(|p| p.2);
            chart
                .draw_series(LineSeries::new(
                    pts.iter().map(|p| (p.0, p.1)),
                    color.stroke_width(2),
                ))
                .map_err(|e| anyhow::anyhow!("{e}"))?
                .label(label)
                .legend(move |(x, y)| {
                    PathElement::new([(x, y), (x + 20, y)], color.stroke_width(3))
                });
            chart
                .draw_series(
                    pts.iter()
                        .map(|p| Circle::new((p.0, p.1), 4, color.filled())),
                )
                .map_err(|e| anyhow::anyhow!("{e}"))?;
            chart
                .draw_series(pts.iter().map(|p| {
                    Text::new(
                        format!("{}", p.2),
                        (p.0, p.1),
                        ("sans-serif", 13).into_font(),
                    )
                }))
                .map_err(|e| anyhow::anyhow!("{e}"))?;
        }
        let mut front: Vec<(f64, f64)> = pareto_front(&r.rows)
            .into_iter()
            .map(|i| (r.rows[i].ms, r.rows[i].rel_rmse.max(1e-6)))
            .collect();
        front.sort_by(|a, b| a.0.total_cmp(&b.0));
        chart
            .draw_series(LineSeries::new(front.clone(), BLACK.stroke_width(1)))
            .map_err(|e| anyhow::anyhow!("{e}"))?
            .label("Pareto front (no setting is both faster and more accurate)")
            .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BLACK.stroke_width(1)));
        chart
            .draw_series(
                front
                    .iter()
                    .map(|p| Circle::new(*p, 8, BLACK.stroke_width(2))),
            )
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 16))
            .position(SeriesLabelPosition::UpperRight)
            .draw()
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        root.present().map_err(|e| anyhow::anyhow!("{e}"))?;
    }
    let img = image::RgbImage::from_raw(w, h, buf)
        .ok_or_else(|| anyhow::anyhow!("plot buffer has the wrong size"))?;
    write_atomic(path, |out| {
        img.write_to(out, image::ImageFormat::Png)?;
        Ok(())
    })?;
    Ok(())
}

/// Writes every output of a finished study into `dir` (each file atomically).
pub fn write_outputs(
    dir: &Path,
    report: &StudyReport,
    frames: &[(String, Frame)],
    exposure: f32,
) -> anyhow::Result<()> {
    save_text(&dir.join("study.csv"), &csv(report))?;
    save_text(&dir.join("study.md"), &markdown(report))?;
    save_text(
        &dir.join("study.json"),
        &(serde_json::to_string_pretty(report)? + "\n"),
    )?;
    plot(report, &dir.join("error_vs_time.png"))?;
    if let Some(m) = &report.multiple_scattering {
        plot_multiple_scattering(m, &dir.join("multiple_scattering.png"))?;
    }
    for (name, f) in frames {
        save_image(
            &dir.join(format!("{name}.png")),
            f.width,
            f.height,
            &f.radiance,
            exposure,
            None,
        )?;
    }
    Ok(())
}
