//! JUnit XML for CI: a test case per run, measurements as properties.

use quick_junit::{NonSuccessKind, Property, Report, TestCase, TestCaseStatus, TestSuite};

use super::problems;
use crate::eval::{RunResult, Verdict};

#[derive(Debug, thiserror::Error)]
#[error("cannot write JUnit XML: {0}")]
pub struct JUnitError(#[from] quick_junit::SerializeError);

/// Six decimals at most, trailing zeros dropped: no float noise in CI logs.
fn number(v: f64) -> String {
    let s = format!("{v:.6}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" {
        "0".to_string()
    } else {
        s.to_string()
    }
}

fn limits_text(low: Option<f64>, high: Option<f64>) -> String {
    match (low, high) {
        (Some(l), Some(h)) => format!("[{}, {}]", number(l), number(h)),
        (Some(l), None) => format!(">= {}", number(l)),
        (None, Some(h)) => format!("<= {}", number(h)),
        (None, None) => "no limit".to_string(),
    }
}

/// One suite `suite_name`; fail → `<failure>`, error → `<error>`.
pub fn to_junit(results: &[RunResult], suite_name: &str) -> Result<String, JUnitError> {
    let mut suite = TestSuite::new(suite_name);
    for r in results {
        let status = match r.verdict {
            Verdict::Pass => TestCaseStatus::success(),
            Verdict::Fail | Verdict::Error => {
                let kind = if r.verdict == Verdict::Fail {
                    NonSuccessKind::Failure
                } else {
                    NonSuccessKind::Error
                };
                let mut status = TestCaseStatus::non_success(kind);
                status.set_message(problems(r));
                status.set_type(r.verdict.as_str());
                status
            }
        };
        let mut case = TestCase::new(r.plan.run_name.as_str(), status);
        case.set_classname(format!("sledge.{}", r.plan.sequence.name()));
        case.add_property(Property::new("controller", r.plan.controller_name.as_str()));
        for m in &r.measurements {
            case.add_property(Property::new(
                m.name.as_str(),
                format!(
                    "{} {} {} {}",
                    number(m.value),
                    m.unit,
                    limits_text(m.low, m.high),
                    m.verdict.as_str()
                ),
            ));
        }
        let out: Vec<String> = r
            .findings
            .iter()
            .map(|f| format!("finding: {f}"))
            .chain(r.notes.iter().cloned())
            .collect();
        if !out.is_empty() {
            case.set_system_out(out.join("\n"));
        }
        suite.add_test_case(case);
    }
    let mut report = Report::new("sledge-bench");
    report.add_test_suite(suite);
    Ok(report.to_string()?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::report::fixtures::three_runs;

    #[test]
    fn one_case_per_run_with_failure_and_error() {
        let runs: Vec<RunResult> = three_runs().into_iter().map(|r| r.0).collect();
        let xml = to_junit(&runs, "campaign quick").unwrap();
        assert!(xml.starts_with("<?xml"), "{xml}");
        assert_eq!(xml.matches("<testcase ").count(), 3, "{xml}");
        assert!(xml.contains(r#"tests="3""#), "{xml}");
        assert!(xml.contains(r#"failures="1""#), "{xml}");
        assert!(xml.contains(r#"errors="1""#), "{xml}");
        assert_eq!(xml.matches("<failure").count(), 1);
        assert_eq!(xml.matches("<error").count(), 1);
        // Properties carry value, unit, limit and verdict; text is escaped.
        assert!(xml.contains(r#"name="travel_time[1-&gt;6]""#), "{xml}");
        assert!(xml.contains("&lt;after&gt;"), "{xml}");
        assert!(xml.contains("s &lt;= 0.8 pass"), "{xml}");
        assert_eq!(number(2.1014999999999997), "2.1015");
        assert_eq!(number(0.0), "0");
        assert_eq!(number(-0.0000001), "0");
        assert_eq!(number(10.0), "10");
    }
}
