//! `psearch render --animate` and `psearch report`: the GIF decodes with
//! the expected frames and size; every page parses as HTML without errors
//! and refers to nothing outside itself; and in headless Chromium (when
//! installed; required in CI with PSEARCH_REQUIRE_BROWSER=1) the player
//! draws, and its slider moved to the end shows the ball where the CSV
//! says it is at the end.

use std::path::{Path, PathBuf};
use std::process::Command;

use html5ever::tendril::TendrilSink;
use markup5ever_rcdom::{Handle, NodeData, RcDom};
use psearch::render::GifOptions;
use psearch_test_support::{experiment, read, temp_dir};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_psearch"))
}

fn run(args: &[&str]) -> String {
    let o = bin().args(args).output().unwrap();
    assert!(
        o.status.success(),
        "psearch {args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// `psearch render far.toml --animate` into a fresh folder.
fn rendered(name: &str) -> PathBuf {
    let out = temp_dir("render", name);
    run(&[
        "render",
        s(&experiment("ball-in-cup/far.toml")),
        "--out",
        s(&out),
        "--animate",
    ]);
    out
}

/// The last row of rollout.csv: (t, ball_x, ball_z).
fn last_csv_row(csv: &Path) -> (f64, f64, f64) {
    let text = read(csv);
    let last = text.trim_end().lines().last().unwrap();
    let f: Vec<&str> = last.split(',').collect();
    (
        f[0].parse().unwrap(),
        f[5].parse().unwrap(),
        f[6].parse().unwrap(),
    )
}

#[test]
fn gif_has_the_expected_frames_and_size_and_decodes() {
    let out = rendered("gif");
    let (t_end, _, _) = last_csv_row(&out.join("rollout.csv"));
    let opts = GifOptions::default();
    let expected = opts.frame_times(t_end).len();
    assert_eq!(expected, (t_end / 0.05 - 1e-9).ceil() as usize + 1);
    let mut decoder = gif::DecodeOptions::new();
    decoder.set_color_output(gif::ColorOutput::RGBA);
    let mut d = decoder
        .read_info(std::fs::File::open(out.join("rollout.gif")).unwrap())
        .unwrap();
    assert_eq!((d.width() as u32, d.height() as u32), opts.size);
    let mut frames = 0;
    let mut first: Option<Vec<u8>> = None;
    let mut changed = false;
    while let Some(frame) = d.read_next_frame().unwrap() {
        assert_eq!(
            (frame.width as u32, frame.height as u32),
            opts.size,
            "frame {frames}"
        );
        assert_eq!(frame.delay, 5, "50 ms per frame");
        match &first {
            None => first = Some(frame.buffer.to_vec()),
            Some(f) => changed |= *f != frame.buffer.to_vec(),
        }
        frames += 1;
    }
    assert_eq!(frames, expected);
    assert!(changed, "every frame is the same picture");
}

/// Parses `html` strictly: no parse error, and no reference to anything
/// outside the page (no src/href/action/poster/srcset other than a
/// fragment, no CSS url() or @import, no fetch or XMLHttpRequest).
fn check_self_contained(html: &str) {
    let dom = html5ever::parse_document(RcDom::default(), Default::default())
        .from_utf8()
        .read_from(&mut html.as_bytes())
        .unwrap();
    let errors = dom.errors.borrow();
    assert!(errors.is_empty(), "HTML parse errors: {errors:?}");
    let mut scripts = String::new();
    let mut elements = 0;
    walk(&dom.document, &mut |node| {
        if let NodeData::Element { name, attrs, .. } = &node.data {
            elements += 1;
            for a in attrs.borrow().iter() {
                let key = a.name.local.to_string();
                let value = a.value.to_string();
                if ["src", "href", "action", "poster", "srcset", "formaction"]
                    .contains(&key.as_str())
                {
                    assert!(
                        value.starts_with('#'),
                        "<{}> refers outside the page: {key}=\"{value}\"",
                        name.local
                    );
                }
                if key == "style" {
                    assert!(!value.contains("url("), "style url(): {value}");
                }
            }
            if &*name.local == "script" || &*name.local == "style" {
                for c in node.children.borrow().iter() {
                    if let NodeData::Text { contents } = &c.data {
                        scripts += &contents.borrow();
                    }
                }
            }
            if &*name.local == "link" || &*name.local == "iframe" || &*name.local == "img" {
                panic!("<{}> in a self-contained page", name.local);
            }
        }
    });
    assert!(elements > 10, "almost empty page");
    for bad in [
        "url(",
        "@import",
        "fetch(",
        "XMLHttpRequest",
        "import(",
        "http:",
        "https:",
    ] {
        assert!(!scripts.contains(bad), "script or style contains {bad}");
    }
}

fn walk(node: &Handle, f: &mut dyn FnMut(&Handle)) {
    f(node);
    for c in node.children.borrow().iter() {
        walk(c, f);
    }
}

#[test]
fn animation_page_is_valid_and_self_contained() {
    let out = rendered("html");
    let html = read(&out.join("rollout.html"));
    check_self_contained(&html);
    assert!(html.contains("class=\"bic-player\""));
    // The data parses and is the CSV's time series.
    let start = html.find("type=\"application/json\"").unwrap();
    let json = &html[html[start..].find('>').unwrap() + start + 1..];
    let json = &json[..json.find("</script>").unwrap()];
    let v: serde_json::Value = serde_json::from_str(&json.replace("<\\/", "</")).unwrap();
    let rows = read(&out.join("rollout.csv")).lines().count() - 1;
    assert_eq!(v["t"].as_array().unwrap().len(), rows);
    assert_eq!(v["ball_x"].as_array().unwrap().len(), rows);
}

#[test]
fn report_of_a_ball_in_cup_run_animates_the_first_and_final_rollouts() {
    let dir = temp_dir("render", "bic-run");
    let o = run(&[
        "run",
        s(&experiment("fig7/eigen-lambda-short.toml")),
        "--out",
        s(&dir),
        "--set",
        "rollouts=4",
        "--report",
    ]);
    assert!(o.contains("report -> "), "{o}");
    let html = read(&dir.join("report.html"));
    check_self_contained(&html);
    assert_eq!(html.matches("class=\"bic-player\"").count(), 2);
    for needle in [
        "Learning curve",
        "peak commanded speed, final mean",
        "limits_hit_rate",
        "rollout 0 (",
        "the final mean",
        "[explorer]",
        "<svg",
    ] {
        assert!(html.contains(needle), "no {needle:?} in the report");
    }
    // `psearch report DIR` writes the same page again.
    run(&["report", s(&dir), "--out", s(&dir.join("again.html"))]);
    assert_eq!(read(&dir.join("again.html")), html);
}

#[test]
fn report_of_a_trajectory_fit_run_draws_target_and_means() {
    let dir = temp_dir("render", "fit-run");
    run(&[
        "run",
        s(&experiment("fig3/correlated-updating.toml")),
        "--out",
        s(&dir),
        "--set",
        "rollouts=40",
    ]);
    let o = run(&["report", s(&dir)]);
    assert!(o.contains("report -> "), "{o}");
    let html = read(&dir.join("report.html"));
    check_self_contained(&html);
    for needle in [
        "Target and the mean",
        "target g_i",
        "initial mean (return 0.",
        "final mean (return ",
    ] {
        assert!(html.contains(needle), "no {needle:?} in the report");
    }
    assert!(!html.contains("class=\"bic-player\""));
}

#[test]
fn report_of_a_grid_sweep_plots_success_against_the_value() {
    let dir = temp_dir("render", "grid-sweep");
    run(&[
        "sweep",
        s(&experiment("fig7/eigen-lambda-short.toml")),
        "--seeds",
        "2",
        "--out",
        s(&dir),
        "--set",
        "rollouts=5",
        "--grid",
        "explorer.beta_0=[1e-6,3e-6]",
        "--report",
    ]);
    let html = read(&dir.join("report.html"));
    check_self_contained(&html);
    for needle in [
        "Learning curves",
        "success_rate",
        "success rate against explorer.beta_0",
        "a sweep folder keeps no configs",
    ] {
        assert!(html.contains(needle), "no {needle:?} in the report");
    }
}

#[test]
fn report_refuses_a_folder_without_results() {
    let dir = temp_dir("render", "empty");
    std::fs::create_dir_all(&dir).unwrap();
    let o = bin().args(["report", s(&dir)]).output().unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("neither a run folder"));
}

// ---------------------------------------------------------------------------
// In a real browser
// ---------------------------------------------------------------------------

/// Headless Chromium, if installed (PSEARCH_CHROMIUM overrides the path).
fn chromium() -> Option<PathBuf> {
    if let Ok(p) = std::env::var("PSEARCH_CHROMIUM") {
        return Some(PathBuf::from(p));
    }
    [
        "/usr/bin/chromium",
        "/usr/bin/chromium-browser",
        "/usr/bin/google-chrome",
    ]
    .iter()
    .map(PathBuf::from)
    .find(|p| p.is_file())
}

/// Runs Chromium headless on `url` with `extra` arguments, in a fresh
/// profile, with the flags this machine's closed network needs.
fn headless(browser: &Path, profile: &Path, extra: &[String], url: &str) -> std::process::Output {
    let _ = std::fs::remove_dir_all(profile);
    let mut c = Command::new(browser);
    c.args([
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--hide-scrollbars",
        "--virtual-time-budget=3000",
    ])
    .arg(format!("--user-data-dir={}", profile.display()))
    .args(extra)
    .arg(url);
    c.output().unwrap()
}

fn attr(dom: &str, name: &str) -> Vec<f64> {
    let key = format!("{name}=\"");
    dom.match_indices(&key)
        .map(|(i, _)| {
            let rest = &dom[i + key.len()..];
            rest[..rest.find('"').unwrap()].parse().unwrap()
        })
        .collect()
}

#[test]
fn browser_draws_the_animation_and_the_slider_end_is_the_csv_end() {
    let Some(browser) = chromium() else {
        assert!(
            std::env::var("PSEARCH_REQUIRE_BROWSER").as_deref() != Ok("1"),
            "PSEARCH_REQUIRE_BROWSER=1 but no chromium is installed"
        );
        eprintln!("note: no chromium found: browser test skipped (apt-get install chromium)");
        return;
    };
    let out = rendered("browser");
    let page = out.join("rollout.html");
    let url = format!("file://{}", page.display());
    let profile = out.join("profile");

    // Slider at the end: the ball drawn where the CSV's last row has it.
    let o = headless(
        &browser,
        &profile,
        &["--dump-dom".into()],
        &format!("{url}#t=end"),
    );
    let dom = String::from_utf8_lossy(&o.stdout);
    assert!(
        dom.contains("data-ready=\"1\""),
        "the player did not start: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let (t, bx, bz) = last_csv_row(&out.join("rollout.csv"));
    let (dt, dx, dz) = (
        attr(&dom, "data-t"),
        attr(&dom, "data-ball-x"),
        attr(&dom, "data-ball-z"),
    );
    assert_eq!(dt.len(), 1);
    assert!((dt[0] - t).abs() < 1e-3, "t {} vs {t}", dt[0]);
    assert!((dx[0] - bx).abs() < 1e-4, "ball x {} vs {bx}", dx[0]);
    assert!((dz[0] - bz).abs() < 1e-4, "ball z {} vs {bz}", dz[0]);

    // A screenshot mid-swing: the canvas shows the ball (red) and the cup (teal).
    let shot = out.join("screenshot.png");
    let o = headless(
        &browser,
        &profile,
        &[
            format!("--screenshot={}", shot.display()),
            "--window-size=900,800".into(),
        ],
        &format!("{url}#t=1.2"),
    );
    assert!(
        shot.is_file(),
        "no screenshot: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let decoder = png::Decoder::new(std::fs::File::open(&shot).unwrap());
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).unwrap();
    let channels = info.color_type.samples();
    let (mut red, mut teal, mut nonwhite) = (0usize, 0usize, 0usize);
    for p in buf[..info.buffer_size()].chunks(channels) {
        let (r, g, b) = (i32::from(p[0]), i32::from(p[1]), i32::from(p[2]));
        if r > 150 && g < 90 && b < 90 {
            red += 1;
        }
        if r < 80 && g > 110 && b > 140 && g < 190 {
            teal += 1;
        }
        if r < 240 || g < 240 || b < 240 {
            nonwhite += 1;
        }
    }
    let total = (info.width * info.height) as usize;
    assert!(nonwhite * 50 > total, "the screenshot is blank");
    assert!(red > 40, "no ball drawn ({red} red pixels)");
    assert!(teal > 40, "no cup drawn ({teal} teal pixels)");
    if let Ok(keep) = std::env::var("PSEARCH_KEEP_SCREENSHOT") {
        std::fs::copy(&shot, keep).unwrap();
    }

    // The report's two players start too.
    let dir = temp_dir("render", "browser-report");
    run(&[
        "run",
        s(&experiment("fig7/eigen-lambda-short.toml")),
        "--out",
        s(&dir),
        "--set",
        "rollouts=3",
        "--report",
    ]);
    let o = headless(
        &browser,
        &profile,
        &["--dump-dom".into()],
        &format!("file://{}#t=end", dir.join("report.html").display()),
    );
    let dom = String::from_utf8_lossy(&o.stdout);
    assert_eq!(dom.matches("data-ready=\"1\"").count(), 2, "{dom}");
}
