//! The numerical-stability battery (`cloudscape stability`) as a test: every case must pass.

#[test]
fn every_stability_case_passes() {
    let report = cloudscape::stability::run();
    let table = cloudscape::stability::markdown(&report);
    eprintln!("{table}");
    let failed: Vec<&str> = report
        .cases
        .iter()
        .filter(|c| !c.pass)
        .map(|c| c.name.as_str())
        .collect();
    assert!(failed.is_empty(), "failed: {failed:?}\n{table}");
    assert!(report.all_pass);
    assert!(report.cases.len() >= 14);
}
