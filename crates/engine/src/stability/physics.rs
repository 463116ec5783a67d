//! The cases on the integrators' numerics: stiff and thin media against the closed form,
//! the phase function's normalisation, and convergence under step refinement.

use super::*;

pub(super) fn stiff_media(out: &mut Vec<CaseResult>) {
    for integrator in [Integrator::Fast, Integrator::Reference] {
        let steps_list: &[u32] = if integrator == Integrator::Fast {
            &[1, 3, 64, 10_000]
        } else {
            &[1]
        };
        let mut values = Vec::new();
        let mut worst = 0.0f64;
        let mut monotone = true;
        for &steps in steps_list {
            let mut prev: Option<(f32, f32)> = None;
            for sigma in [1e-6f32, 1e-4, 1e-2, 0.1, 1.0, 10.0] {
                let (l, t, expect) = uniform_ray(integrator, sigma, 1000.0, 0.05, steps);
                values.push(l as f64);
                values.push(t as f64);
                let rel = ((l - expect) / expect).abs() as f64;
                worst = worst.max(if rel.is_finite() { rel } else { f64::INFINITY });
                // Denser: never more transmissive, never brighter behind (T · background).
                if let Some((_, pt)) = prev {
                    monotone &= t <= pt;
                }
                // Bound: single scattering with T_sun ≤ 1 can never exceed E·albedo·p.
                monotone &= l <= 2.0 * 0.9 * henyey_greenstein(0.7, 0.0) * 1.0001;
                prev = Some((l, t));
            }
        }
        out.push(
            Case {
                name: "stiff media: uniform box, closed form",
                params: format!(
                    "{}; σt 1e-6…10 /m over 1 km; view_steps {:?} (τ per step 1e-7…1e4)",
                    integrator.as_str(),
                    steps_list
                ),
                values,
                error: Some(worst),
                bound: Some(0.01),
                extra_ok: monotone,
            }
            .finish(),
        );
    }
}

pub(super) fn phase_function(out: &mut Vec<CaseResult>) {
    let mut worst = 0.0f64;
    let mut values = Vec::new();
    for g in [-0.9999f32, -0.999, -0.9, -0.5, 0.0, 0.5, 0.9, 0.999, 0.9999] {
        let n = 400_000;
        let (mut m0, mut m1) = (0.0f64, 0.0f64);
        for k in 0..n {
            let (u0, u1) = (k as f64 / n as f64, (k + 1) as f64 / n as f64);
            let (a, b) = (1.0 - 2.0 * u0.powi(3), 1.0 - 2.0 * u1.powi(3));
            let (a, b) = if g < 0.0 { (-a, -b) } else { (a, b) };
            let mu = 0.5 * (a + b);
            let p = henyey_greenstein(g, mu as f32) as f64;
            values.push(p);
            m0 += 2.0 * std::f64::consts::PI * p * (a - b).abs();
            m1 += 2.0 * std::f64::consts::PI * p * mu * (a - b).abs();
        }
        if g.abs() <= 0.999 {
            worst = worst.max((m0 - 1.0).abs()).max((m1 - g as f64).abs());
        }
    }
    let parse = |g: &str| parse_scene(&format!("[clouds]\nphase_g = {g}\n"), "case").is_ok();
    let contract =
        !parse("1.0") && !parse("-1.0") && !parse("1.5") && parse("0.9999") && parse("-0.9999");
    out.push(
        Case {
            name: "phase function: HG normalised, mean cosine g",
            params:
                "g −0.9999…0.9999; |∫p dΩ − 1| and |⟨cos⟩ − g| for |g| ≤ 0.999; g = ±1, 1.5 refused"
                    .into(),
            values,
            error: Some(worst),
            bound: Some(1e-3),
            extra_ok: contract,
        }
        .finish(),
    );
}

pub(super) fn convergence(out: &mut Vec<CaseResult>) {
    let reference = render(&small(&["render.integrator=reference"], 32, 24));
    let steps = [8u32, 16, 32, 64];
    let errors: Vec<f64> = steps
        .iter()
        .map(|n| {
            rel_rmse(
                &render(&small(&[&format!("render.view_steps={n}")], 32, 24)),
                &reference,
            )
        })
        .collect();
    // Observed order: least-squares slope of log error against log steps.
    let (xs, ys): (Vec<f64>, Vec<f64>) = steps
        .iter()
        .zip(&errors)
        .map(|(n, e)| ((*n as f64).ln(), e.max(1e-12).ln()))
        .unzip();
    let (mx, my) = (xs.iter().sum::<f64>() / 4.0, ys.iter().sum::<f64>() / 4.0);
    let slope = xs
        .iter()
        .zip(&ys)
        .map(|(x, y)| (x - mx) * (y - my))
        .sum::<f64>()
        / xs.iter().map(|x| (x - mx).powi(2)).sum::<f64>();
    let never_worse = errors.windows(2).all(|w| w[1] <= w[0] * 1.05);
    out.push(
        Case {
            name: "convergence of `fast` toward `reference`",
            params: format!(
                "view_steps {steps:?}: rel. RMSE {:?}; observed order {:.2}",
                errors
                    .iter()
                    .map(|e| (e * 1e4).round() / 1e4)
                    .collect::<Vec<_>>(),
                -slope
            ),
            values: errors.clone(),
            error: errors.last().copied(),
            bound: Some(0.05),
            extra_ok: never_worse,
        }
        .finish(),
    );
    // Stiff case: refining never makes it worse.
    let stiff: Vec<f64> = [1u32, 4, 16, 64]
        .iter()
        .map(|n| {
            let (l, _, e) = uniform_ray(Integrator::Fast, 1.0, 1000.0, 3.0, *n);
            ((l - e) / e).abs() as f64
        })
        .collect();
    out.push(
        Case {
            name: "convergence: refining a stiff case never hurts",
            params: format!(
                "fast, σt = 1 /m, steps 1, 4, 16, 64: rel. errors {:?}",
                stiff.iter().map(|e| format!("{e:.1e}")).collect::<Vec<_>>()
            ),
            values: stiff.clone(),
            error: stiff.iter().copied().reduce(f64::max),
            bound: Some(0.01),
            extra_ok: stiff.windows(2).all(|w| w[1] <= w[0] + 1e-6),
        }
        .finish(),
    );
}

pub(super) fn reference_convergence(out: &mut Vec<CaseResult>) {
    let s = small(&["render.integrator=reference"], 16, 12);
    let at = |r: f32| {
        let mut m = RenderManager::new();
        m.reference_refinement = r;
        m.render(&s)
    };
    let (f1, f2, f4) = (at(1.0), at(2.0), at(4.0));
    let (d1, d2) = (rel_rmse(&f1, &f4), rel_rmse(&f2, &f4));
    let order = if d2 > 0.0 && d1 > 0.0 {
        (d1 / d2).log2()
    } else {
        f64::INFINITY
    };
    out.push(
        Case {
            name: "convergence of `reference` under step refinement",
            params: format!(
                "steps ÷1, ÷2 vs ÷4: rel. RMSE {d1:.2e}, {d2:.2e}; observed order {order:.2}"
            ),
            values: frame_values(&f1),
            error: Some(d1),
            bound: Some(1e-3),
            extra_ok: d2 <= d1 * 1.05,
        }
        .finish(),
    );
}
