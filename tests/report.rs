//! `axlewatch report` in a real browser: a simulated run replayed into a journal, its report
//! written, then loaded by headless Chromium (Debian's `chromium`, which `scripts/test.sh`
//! installs). The page must load with no console message, show every alarm of the journal
//! with the windows that raised it, and leave a screenshot in `target/report-test/`.

mod common;

use common::{bin, render, repo};
use std::path::Path;
use std::process::{Command, Output};

fn chromium(args: &[&str], page: &Path) -> Output {
    let exe = ["chromium", "chromium-browser"]
        .into_iter()
        .find(|c| {
            Command::new(c)
                .arg("--version")
                .output()
                .is_ok_and(|o| o.status.success())
        })
        .expect("no chromium: install Debian's chromium (scripts/test.sh does)");
    Command::new(exe)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--no-first-run",
            "--enable-logging=stderr",
            "--log-level=0",
        ])
        .args(args)
        .arg(format!("file://{}", page.display()))
        .output()
        .unwrap()
}

#[test]
fn the_report_of_a_run_opens_offline_with_every_alarm_and_no_console_message() {
    let out = repo().join("target/report-test");
    std::fs::create_dir_all(&out).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("run.log");
    render("simulator/scenarios/short.toml", &log);
    let db = dir.path().join("run.db");
    let replay_json = dir.path().join("replay.json");
    let route = dir.path().join("run.route.geojson");
    let o = Command::new(bin("axlewatch"))
        .arg("replay")
        .arg(&log)
        .arg("--route")
        .arg(&route)
        .args(["--route-start", "gnss", "--quiet", "--journal"])
        .arg(&db)
        .arg("--json")
        .arg(&replay_json)
        .env("AXLEWATCH__ICEORYX2__ENABLED", "false")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let replayed: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&replay_json).unwrap()).unwrap();
    common::assert_replay_records_valid(&replayed, "replay --json");
    let ids: Vec<String> = {
        let o = Command::new(bin("axlewatch"))
            .args(["alarms", "--format", "jsonl", "--db"])
            .arg(&db)
            .output()
            .unwrap();
        assert!(o.status.success());
        let records: Vec<serde_json::Value> = String::from_utf8(o.stdout)
            .unwrap()
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        common::assert_json_records_valid(&records, "alarms --format jsonl");
        records
            .iter()
            .map(|r| r["id"].as_str().unwrap().to_string())
            .collect()
    };
    assert!(ids.len() >= 5, "the short run raises alarms: {ids:?}");

    let page = out.join("report.html");
    let o = Command::new(bin("axlewatch"))
        .arg("report")
        .arg("--db")
        .arg(&db)
        .arg("--route")
        .arg(&route)
        .arg("--replay")
        .arg(&replay_json)
        .arg("--out")
        .arg(&page)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let html = std::fs::read_to_string(&page).unwrap();
    // Without the replay's summary, the run's counters come from the journal.
    let from_journal = out.join("report-journal.html");
    let o = Command::new(bin("axlewatch"))
        .arg("report")
        .arg("--db")
        .arg(&db)
        .arg("--out")
        .arg(&from_journal)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let journal_html = std::fs::read_to_string(&from_journal).unwrap();
    assert!(
        journal_html.contains("<h3>counters of run replay-")
            && journal_html.contains("<tr><td>frames</td>"),
        "{journal_html}"
    );
    assert!(html.contains("<h3>counters of the replay ("));
    // Self-contained: nothing fetched from anywhere.
    for remote in ["http://", "https://", "src=\"//"] {
        let outside = html.match_indices(remote).filter(|(i, _)| {
            // The SVG namespace is a name, not a fetch.
            !html[*i..].starts_with("http://www.w3.org/2000/svg")
        });
        assert_eq!(outside.count(), 0, "{remote} in the report");
    }

    let dom = chromium(&["--dump-dom"], &page);
    assert!(
        dom.status.success(),
        "{}",
        String::from_utf8_lossy(&dom.stderr)
    );
    let text = String::from_utf8_lossy(&dom.stdout);
    let console: Vec<&str> = std::str::from_utf8(&dom.stderr)
        .unwrap_or_default()
        .lines()
        .filter(|l| l.contains(":CONSOLE"))
        .collect();
    assert!(console.is_empty(), "console messages: {console:#?}");
    let body = text
        .find("<body")
        .map(|i| &text[i..text[i..].find('>').unwrap() + i]);
    let images = html.matches("<img class=\"evidence\"").count();
    assert_eq!(
        body,
        Some(
            format!(
                "<body data-rendered=\"{}\" data-evidence=\"{images}\"",
                ids.len()
            )
            .as_str()
        ),
        "the script ran over every row with no error, and the browser decoded every evidence image"
    );
    for id in &ids {
        assert!(text.contains(id.as_str()), "alarm {id} not on the page");
    }
    // Every alarm shows the windows that raised it, one per axle that saw it.
    assert_eq!(html.matches("<details><summary>").count(), ids.len());
    assert!(images >= ids.len(), "{images} evidence images");
    let shot = out.join("report.png");
    let _ = std::fs::remove_file(&shot);
    let o = chromium(
        &[
            "--window-size=1280,1800",
            &format!("--screenshot={}", shot.display()),
        ],
        &page,
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(
        std::fs::metadata(&shot).unwrap().len() > 10_000,
        "a screenshot of the page"
    );
    println!("report: {}, screenshot: {}", page.display(), shot.display());
}
