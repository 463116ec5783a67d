//! `cloudscape stability` as a Markdown table.

use cloudscape::stability::Report;

/// The report as a Markdown table.
pub fn markdown(report: &Report) -> String {
    let mut s = String::from(
        "| case | parameters | finite | min | max | error | bound | pass |\n|---|---|---|---|---|---|---|---|\n",
    );
    let num = |x: Option<f64>| x.map_or("–".to_string(), |v| format!("{v:.2e}"));
    for c in &report.cases {
        s.push_str(&format!(
            "| {} | {} | {} | {:.3e} | {:.3e} | {} | {} | {} |\n",
            c.name.replace('|', "\\|"),
            c.params.replace('|', "\\|"),
            if c.finite { "yes" } else { "NO" },
            c.min,
            c.max,
            num(c.error),
            num(c.bound),
            if c.pass { "pass" } else { "FAIL" }
        ));
    }
    s
}
