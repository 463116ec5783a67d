//! The numerical-stability battery (`cloudscape stability`) as a test: every case must pass.

#[test]
fn every_stability_case_passes() {
    let report = cloudscape::stability::run();
    for c in &report.cases {
        eprintln!("{c:?}");
    }
    let failed: Vec<_> = report.cases.iter().filter(|c| !c.pass).collect();
    assert!(failed.is_empty(), "failed: {failed:#?}");
    assert!(report.all_pass);
    assert!(report.cases.len() >= 14);
}
