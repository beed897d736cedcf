//! `campaign report` end to end: a simulated campaign collected, its report written, and the
//! page opened in a real headless browser (Debian's Chromium): every figure decodes, none is
//! missing, the screenshot is a picture and not a blank page. The coverage figure counts the
//! plan's waypoints exactly as the planner did; a damaged recording is left out and named, and
//! the rest is still drawn.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use scensory_report::campaign::{CampaignFacts, CellCount};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;

mod common;

use common::{collect_sim, example, scensory, text};

/// The small simulated campaign collected into `dir`.
fn collect(dir: &Path) {
    collect_sim(&example("campaign-sim.toml"), dir, &[]);
}

/// Runs `campaign report DIR --json`; its exit code and what it wrote.
fn report(dir: &Path) -> (Option<i32>, Value) {
    let o = scensory(&["campaign", "report", dir.to_str().unwrap(), "--json"]);
    let v = serde_json::from_slice(&o.stdout)
        .unwrap_or_else(|e| panic!("{e}: {}\n{}", text(&o.stdout), text(&o.stderr)));
    (o.status.code(), v)
}

/// Debian's Chromium (`SCENSORY_CHROMIUM` names another); the browser is part of the test
/// setup, as the Python readers are.
fn chromium() -> PathBuf {
    if let Some(p) = std::env::var_os("SCENSORY_CHROMIUM") {
        return PathBuf::from(p);
    }
    for name in ["chromium", "chromium-browser", "google-chrome"] {
        if Command::new(name)
            .arg("--version")
            .output()
            .is_ok_and(|o| o.status.success())
        {
            return PathBuf::from(name);
        }
    }
    panic!(
        "no Chromium: `apt-get install chromium` (.ci/run installs it) or set SCENSORY_CHROMIUM"
    );
}

/// Chromium, headless, on `page` with `args`; its stdout.
fn browse(page: &Path, profile: &Path, args: &[&str]) -> String {
    let o = Command::new(chromium())
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--hide-scrollbars",
            "--virtual-time-budget=10000",
        ])
        .arg(format!("--user-data-dir={}", profile.display()))
        .args(args)
        .arg(format!("file://{}", page.display()))
        .output()
        .expect("run chromium");
    assert!(o.status.success(), "chromium: {}", text(&o.stderr));
    text(&o.stdout)
}

/// What the page's images came to in the browser, written into the DOM by a probe script
/// added to a copy of the page: `images=N broken=M narrowest=W`.
const PROBE: &str = "<script>window.addEventListener('load',()=>{const im=[...document.images];\
const p=document.createElement('pre');p.id='probe';\
p.textContent='images='+im.length+' broken='+im.filter(i=>!i.complete||i.naturalWidth==0).length\
+' narrowest='+Math.min(...im.map(i=>i.naturalWidth));document.body.appendChild(p);});</script>";

#[test]
fn the_report_opens_in_a_headless_browser_with_every_figure() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("c");
    collect(&dir);
    let (code, w) = report(&dir);
    assert_eq!(code, Some(0), "{w}");
    let html = PathBuf::from(w["html"].as_str().unwrap());
    assert_eq!(html, dir.join("report").join("report.html"));
    let figures = w["figures"].as_array().unwrap();
    assert_eq!(w["trials"], 6, "one figure per completed trial");
    assert_eq!(figures.len(), 4 + 6, "four of the campaign, one per trial");
    for f in figures {
        let png = image::open(f.as_str().unwrap()).unwrap();
        assert!(png.width() >= 500 && png.height() >= 150, "{f}");
    }
    let page = std::fs::read_to_string(&html).unwrap();
    assert_eq!(page.matches("src=\"data:image/png;base64,").count(), 10);
    assert!(
        !page.contains("src=\"http") && !page.contains("href=\"http"),
        "opens offline"
    );
    for id in ["d01-s01", "d02-s03"] {
        assert!(
            page.contains(&format!("href=\"#trial-{id}\"")),
            "{id} linked"
        );
    }

    // The browser: every image decodes.
    let probed = tmp.path().join("probed.html");
    std::fs::write(&probed, page.replace("</body>", &format!("{PROBE}</body>"))).unwrap();
    let profile = tmp.path().join("profile");
    let dom = browse(&probed, &profile, &["--dump-dom"]);
    let line = dom
        .lines()
        .find_map(|l| l.split("<pre id=\"probe\">").nth(1))
        .unwrap_or_else(|| panic!("the probe did not run:\n{}", &dom[..dom.len().min(2000)]));
    let probe: Vec<(&str, i64)> = line
        .trim_end_matches("</pre></body></html>")
        .split_whitespace()
        .filter_map(|kv| kv.split_once('='))
        .map(|(k, v)| (k, v.parse().unwrap_or(-1)))
        .collect();
    assert_eq!(
        probe,
        vec![("images", 10), ("broken", 0), ("narrowest", 560)],
        "{line}"
    );

    // And a screenshot of the page is a picture, not a blank.
    let shot = tmp.path().join("shot.png");
    browse(
        &html,
        &profile,
        &[
            "--window-size=1280,3000",
            &format!("--screenshot={}", shot.display()),
        ],
    );
    let img = image::open(&shot).unwrap().to_rgb8();
    let inked = img
        .pixels()
        .filter(|p| p.0.iter().any(|c| *c < 200))
        .count();
    let share = inked as f64 / (img.width() * img.height()) as f64;
    eprintln!(
        "screenshot {}x{} px, {} bytes, {:.1} % inked; {} figures",
        img.width(),
        img.height(),
        std::fs::metadata(&shot).unwrap().len(),
        100.0 * share,
        figures.len()
    );
    assert_eq!((img.width(), img.height()), (1280, 3000));
    assert!(share > 0.05, "{:.3} of the screenshot is drawn", share);
}

#[test]
fn coverage_counts_the_plan_as_the_planner_did_and_damage_is_left_out() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("c");
    collect(&dir);

    // Planned per cell, by the report, against plan.json's own coverage of the whole campaign.
    let facts = CampaignFacts::read(&dir, &mut |_, _| {}).unwrap();
    let cells = CellCount::of(&facts).unwrap();
    let plan: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("plan.json")).unwrap()).unwrap();
    let campaign = &plan["coverage"]["campaign"];
    let c = &cells.coverage;
    for (ai, a) in campaign["arrays"].as_array().unwrap().iter().enumerate() {
        for (b, bin) in scensory_labeling::DirectionBin::ALL.iter().enumerate() {
            assert_eq!(
                cells.planned[c.bin_cell(ai, *bin)] as u64,
                a["bins"][b].as_u64().unwrap(),
                "array {ai} bin {b}"
            );
        }
        for (s, n) in a["slices"].as_array().unwrap().iter().enumerate() {
            assert_eq!(
                cells.planned[c.slice_cell(ai, s)] as u64,
                n.as_u64().unwrap()
            );
        }
    }
    // Every trial completed: presented within a waypoint or two of planned in every cell (a
    // dish presented within the arm's accuracy of a boundary may count on the other side).
    for (p, n) in cells.presented.iter().zip(&cells.planned) {
        assert!(p.abs_diff(*n) <= 2, "presented {p} of {n}");
    }
    assert!(cells.presented.iter().sum::<usize>() > 0);

    // A truncated recording is named and left out; the other five are drawn.
    let victim = dir.join("recordings").join("d01-s02.mcap");
    let bytes = std::fs::read(&victim).unwrap();
    std::fs::write(&victim, &bytes[..bytes.len() / 2]).unwrap();
    let (code, w) = report(&dir);
    assert_eq!(code, Some(5), "a report with a recording left out: {w}");
    assert_eq!(w["trials"], 5);
    assert_eq!(w["figures"].as_array().unwrap().len(), 4 + 5);
    let left = w["unreadable"].as_array().unwrap();
    assert_eq!(left.len(), 1);
    assert!(
        left[0]["file"].as_str().unwrap().ends_with("d01-s02.mcap"),
        "{w}"
    );
    let page = std::fs::read_to_string(dir.join("report/report.html")).unwrap();
    assert!(page.contains("Left out") && page.contains("d01-s02.mcap"));

    // No campaign there: an error naming the plan it looked for, and no report.
    let o = scensory(&[
        "campaign",
        "report",
        tmp.path().join("none").to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(text(&o.stderr).contains("plan.json"), "{}", text(&o.stderr));
    assert!(!tmp.path().join("none/report/report.html").exists());
}
