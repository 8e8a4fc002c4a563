//! JUnit XML for CI, valid against the Jenkins xUnit plugin's `junit-10.xsd`
//! (shipped in `tests/xsd/`): one suite named after the campaign, one test
//! case per run (`classname` = sequence.controller), `time` on every suite
//! and case, the failure reason and the measurement table in the element
//! body and in `system-out` (GitLab and Jenkins show the body, not the
//! `message` attribute).

use std::io;

use quick_xml::events::{BytesDecl, BytesText, Event};
use quick_xml::Writer;

use super::{devices, iso8601, merged_properties, problems, table, ReportRun, Session};
use sledge_judge::eval::Verdict;

#[derive(Debug, thiserror::Error)]
#[error("cannot write JUnit XML: {0}")]
pub struct JUnitError(#[from] io::Error);

/// Seconds with millisecond precision, as the XSD's `SUREFIRE_TIME` allows.
fn seconds(s: f64) -> String {
    format!("{:.3}", if s.is_finite() && s > 0.0 { s } else { 0.0 })
}

/// A run's time: wall clock when known, else the device time it covered.
fn run_time(run: &ReportRun) -> f64 {
    run.ctx.wall_s.or(run.ctx.device_s).unwrap_or(0.0)
}

/// What a CI page shows for one run: verdict, problems, the table, paths.
fn run_text(run: &ReportRun) -> String {
    let r = &run.result;
    let mut text = format!("{}: {}\n", r.plan.run_name, r.verdict.as_str());
    if let Some(d) = &run.ctx.device {
        text.push_str(&format!("device: {}\n", d.summary()));
    }
    let p = problems(r);
    if !p.is_empty() {
        text.push_str(&p);
        text.push('\n');
    }
    text.push('\n');
    text.push_str(&table::measurements_table(r, false));
    text.push('\n');
    for f in &r.findings {
        text.push_str("finding: ");
        text.push_str(f);
        text.push('\n');
    }
    for n in &r.notes {
        text.push_str("note: ");
        text.push_str(n);
        text.push('\n');
    }
    if let Some(p) = &run.ctx.recording {
        text.push_str(&format!("recording: {}\n", p.display()));
    }
    if let Some(p) = &run.ctx.plot {
        text.push_str(&format!("plot: {}\n", p.display()));
    }
    text
}

/// The report; `session.suite` names the suite (campaign or sequence).
pub fn to_junit(runs: &[ReportRun], session: &Session) -> Result<String, JUnitError> {
    if runs.is_empty() {
        // No run judged is never a green build: one error case says why.
        let why = session.stopped.as_deref().unwrap_or("no run was judged");
        return junit_bench_error(&session.suite, why, session);
    }
    let count = |v: Verdict| runs.iter().filter(|r| r.result.verdict == v).count();
    let (tests, failures, errors) = (runs.len(), count(Verdict::Fail), count(Verdict::Error));
    let total: f64 = runs.iter().map(run_time).sum();
    let time = seconds(session.duration_s.max(total));
    let mut w = Writer::new_with_indent(Vec::new(), b' ', 2);
    w.write_event(Event::Decl(BytesDecl::new("1.0", Some("UTF-8"), None)))?;
    let (tests, failures, errors) = (tests.to_string(), failures.to_string(), errors.to_string());
    w.create_element("testsuites")
        .with_attributes([
            ("name", "sledge-bench"),
            ("tests", tests.as_str()),
            ("failures", failures.as_str()),
            ("errors", errors.as_str()),
            ("time", time.as_str()),
        ])
        .write_inner_content(|w| {
            let timestamp = iso8601(session.started_unix_ns);
            w.create_element("testsuite")
                .with_attributes([
                    ("name", session.suite.as_str()),
                    ("tests", tests.as_str()),
                    ("failures", failures.as_str()),
                    ("errors", errors.as_str()),
                    ("skipped", "0"),
                    ("time", time.as_str()),
                    ("timestamp", timestamp.as_str()),
                    ("hostname", session.hostname.as_str()),
                ])
                .write_inner_content(|w| {
                    w.create_element("properties").write_inner_content(|w| {
                        for (k, v) in [
                            ("tool", session.tool.name.as_str()),
                            ("tool_version", session.tool.version.as_str()),
                            ("git_revision", session.tool.git_revision.as_str()),
                        ] {
                            w.create_element("property")
                                .with_attributes([("name", k), ("value", v)])
                                .write_empty()?;
                        }
                        // What was tested (values that differ by run joined).
                        for (k, v) in merged_properties(&devices(runs)) {
                            w.create_element("property")
                                .with_attributes([("name", k.as_str()), ("value", v.as_str())])
                                .write_empty()?;
                        }
                        Ok(())
                    })?;
                    for run in runs {
                        case(w, run)?;
                    }
                    Ok(())
                })?;
            Ok(())
        })?;
    let mut xml = String::from_utf8(w.into_inner()).map_err(io::Error::other)?;
    xml.push('\n');
    Ok(xml)
}

/// A report with one `<error>` case when the bench failed before it had
/// any plan (bad campaign file): CI still gets a report saying why.
pub fn junit_bench_error(suite: &str, why: &str, session: &Session) -> Result<String, JUnitError> {
    let mut w = Writer::new_with_indent(Vec::new(), b' ', 2);
    w.write_event(Event::Decl(BytesDecl::new("1.0", Some("UTF-8"), None)))?;
    let time = seconds(session.duration_s);
    let timestamp = iso8601(session.started_unix_ns);
    w.create_element("testsuites")
        .with_attributes([
            ("name", "sledge-bench"),
            ("tests", "1"),
            ("failures", "0"),
            ("errors", "1"),
            ("time", time.as_str()),
        ])
        .write_inner_content(|w| {
            w.create_element("testsuite")
                .with_attributes([
                    ("name", suite),
                    ("tests", "1"),
                    ("failures", "0"),
                    ("errors", "1"),
                    ("skipped", "0"),
                    ("time", time.as_str()),
                    ("timestamp", timestamp.as_str()),
                    ("hostname", session.hostname.as_str()),
                ])
                .write_inner_content(|w| {
                    w.create_element("testcase")
                        .with_attributes([
                            ("name", suite),
                            ("classname", "sledge-bench"),
                            ("time", time.as_str()),
                        ])
                        .write_inner_content(|w| {
                            w.create_element("error")
                                .with_attributes([("message", why), ("type", "error")])
                                .write_text_content(BytesText::new(why))?;
                            Ok(())
                        })?;
                    Ok(())
                })?;
            Ok(())
        })?;
    let mut xml = String::from_utf8(w.into_inner()).map_err(io::Error::other)?;
    xml.push('\n');
    Ok(xml)
}

fn case(w: &mut Writer<Vec<u8>>, run: &ReportRun) -> io::Result<()> {
    let r = &run.result;
    let classname = format!("{}.{}", r.plan.sequence.name(), r.plan.controller_name);
    let time = seconds(run_time(run));
    let text = run_text(run);
    w.create_element("testcase")
        .with_attributes([
            ("name", r.plan.run_name.as_str()),
            ("classname", classname.as_str()),
            ("time", time.as_str()),
        ])
        .write_inner_content(|w| {
            let element = match r.verdict {
                Verdict::Pass => None,
                Verdict::Fail => Some("failure"),
                Verdict::Error => Some("error"),
            };
            if let Some(element) = element {
                let message = problems(r);
                w.create_element(element)
                    .with_attributes([("message", message.as_str()), ("type", r.verdict.as_str())])
                    .write_text_content(BytesText::new(&text))?;
            }
            w.create_element("system-out")
                .write_text_content(BytesText::new(&text))?;
            Ok(())
        })?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::report::fixtures::{session, three_runs};

    #[test]
    fn one_case_per_run_with_failure_and_error_bodies() {
        let runs = three_runs();
        let xml = to_junit(&runs, &session()).unwrap();
        assert!(xml.starts_with("<?xml"), "{xml}");
        assert_eq!(xml.matches("<testcase ").count(), 3, "{xml}");
        assert!(
            xml.contains(
                r#"<testsuite name="campaign quick" tests="3" failures="1" errors="1" skipped="0""#
            ),
            "{xml}"
        );
        assert!(
            !xml.contains(
                "<testsuites name=\"sledge-bench\" tests=\"3\" failures=\"1\" errors=\"1\" skipped"
            ),
            "{xml}"
        );
        assert_eq!(xml.matches("<failure").count(), 1);
        assert_eq!(xml.matches("<error").count(), 1);
        assert!(
            xml.contains(r#"timestamp="2026-12-17T08:00:00.000Z""#),
            "{xml}"
        );
        assert!(xml.contains(r#"hostname="bench-host""#), "{xml}");
        // The reason and the table are in the body; text is escaped.
        let failure = &xml[xml.find("<failure").unwrap()..xml.find("</failure>").unwrap()];
        assert!(failure.contains("oscillation[1-&gt;6]"), "{failure}");
        assert!(failure.contains("travel_time[1-&gt;6]"), "{failure}");
        let error = &xml[xml.find("<error").unwrap()..xml.find("</error>").unwrap()];
        assert!(
            error.contains("link lost &lt;after&gt; 3 retries"),
            "{error}"
        );
        assert!(xml.contains("recording: rec/pass.mcap"), "{xml}");
        // `time` on every suite and case.
        assert_eq!(xml.matches(" time=\"").count(), 2 + 3, "{xml}");
        assert!(
            !xml.contains("<properties>\n      <property name=\"travel"),
            "{xml}"
        );
        // What was tested, as suite properties.
        for p in [
            r#"<property name="device_kind" value="emulated-board"/>"#,
            r#"<property name="firmware_build_id" value="1a2b3c4d"/>"#,
            r#"<property name="board_id" value="000000f1"/>"#,
            r#"<property name="plant_seed" value="7"/>"#,
        ] {
            assert!(xml.contains(p), "{p} in {xml}");
        }
        assert!(
            xml.contains("device: emulated-board, firmware 0.1.0"),
            "{xml}"
        );
        assert_eq!(seconds(6.12345), "6.123");
        assert_eq!(seconds(f64::NAN), "0.000");
    }
}
