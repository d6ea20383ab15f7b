//! The live web view (`serve --web-addr`): its JSON routes and errors, its event stream, and
//! the page itself in headless Chromium, which must see an episode advance while it is being
//! stepped and leaves a screenshot.
//!
//! The browser test needs Debian's `chromium` (`scripts/setup-browser.sh` installs it); it
//! fails, naming that script, when the browser is missing. `CHROMIUM=/path/to/chromium`
//! picks another binary.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use explorer_server::service::ServerConfig;
use explorer_tests::{create, create_episode, http_get, pb, step, TestServer};
use pb::explorer_client::ExplorerClient;
use serde_json::Value;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tonic::transport::Channel;

async fn web_server() -> (TestServer, SocketAddr) {
    let server = TestServer::start_with_web(ServerConfig::default()).await;
    let web = server.web_addr.expect("a web address");
    (server, web)
}

fn parse(body: &str) -> Value {
    serde_json::from_str(body).unwrap_or_else(|e| panic!("JSON ({e}): {body}"))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn routes_serve_the_page_the_list_and_scenes_and_404_json_otherwise() {
    let (server, web) = web_server().await;
    let mut c = server.client().await;
    let (id, _) = create_episode(&mut c, create(4, 300)).await;
    for _ in 0..6 {
        c.step(step(&id, [0.1, 0.0])).await.unwrap();
    }

    let (status, page) = http_get(web, "/").await;
    assert_eq!(status, 200);
    assert!(page.contains("<canvas id=\"view\""), "{page}");

    let (status, list) = http_get(web, "/api/episodes").await;
    assert_eq!(status, 200);
    let list = parse(&list);
    assert_eq!(list.as_array().map(Vec::len), Some(1), "{list}");
    assert_eq!(list[0]["id"], id.as_str());
    assert_eq!(list[0]["step"], 6);
    assert_eq!(list[0]["outcome"], Value::Null);

    let (status, scene) = http_get(web, &format!("/api/episodes/{id}/scene")).await;
    assert_eq!(status, 200);
    let scene = parse(&scene);
    assert_eq!(scene["step"], 6);
    assert_eq!(scene["caption"], id.as_str());
    let trail = scene["trail"].as_array().expect("a trail");
    let steps: Vec<u64> = trail.iter().map(|s| s["step"].as_u64().unwrap()).collect();
    assert_eq!(steps, [0, 1, 2, 3, 4, 5, 6]);
    assert_eq!(trail[6]["ucav"], scene["ucav"]["position"]);

    for path in [
        "/api/episodes/ep-00000000-1/scene".to_owned(),
        "/api/episodes/nonsense/events".to_owned(),
        format!("/api/episodes/{id}x/scene"),
        "/api/episodes/%FF%FE/scene".to_owned(),
        "/no/such/page".to_owned(),
    ] {
        let (status, body) = http_get(web, &path).await;
        assert!(status == 404 || status == 400, "{path}: {status} {body}");
        if status == 404 {
            assert!(parse(&body)["error"].is_string(), "{path}: {body}");
        }
    }

    // A closed episode is gone from the view too.
    c.close_episode(pb::CloseEpisodeRequest {
        episode_id: id.clone(),
    })
    .await
    .unwrap();
    let (status, _) = http_get(web, &format!("/api/episodes/{id}/scene")).await;
    assert_eq!(status, 404);
    // The server still serves after all of that.
    let (status, list) = http_get(web, "/api/episodes").await;
    assert_eq!((status, parse(&list)), (200, Value::Array(vec![])));
    server.stop().await.unwrap();
}

/// Reads the event stream of `id` until `count` `scene` events have arrived; returns their
/// data, parsed.
async fn read_events(web: SocketAddr, id: &str, count: usize) -> Vec<Value> {
    let mut s = tokio::net::TcpStream::connect(web).await.expect("connect");
    let request = format!(
        "GET /api/episodes/{id}/events HTTP/1.1\r\nHost: localhost\r\nAccept: text/event-stream\r\n\r\n"
    );
    s.write_all(request.as_bytes()).await.expect("write");
    let mut text = String::new();
    let mut buf = [0u8; 65536];
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        // Complete events only: those followed by the blank line that ends an event.
        let complete = text.rfind("\n\n").map_or("", |end| &text[..end]);
        let events: Vec<Value> = complete
            .split("\n\n")
            .filter(|event| event.lines().any(|l| l == "event: scene"))
            .filter_map(|event| event.lines().find_map(|l| l.strip_prefix("data: ")))
            .map(parse)
            .collect();
        if events.len() >= count {
            return events;
        }
        assert!(Instant::now() < deadline, "too few events in {text}");
        let n = tokio::time::timeout(Duration::from_secs(10), s.read(&mut buf))
            .await
            .expect("events within 10 s")
            .expect("read");
        assert!(n > 0, "the stream ended early: {text}");
        text.push_str(&String::from_utf8_lossy(&buf[..n]));
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_event_stream_sends_the_trajectory_then_only_what_is_new() {
    let (server, web) = web_server().await;
    let mut c = server.client().await;
    let (id, _) = create_episode(&mut c, create(6, 300)).await;
    c.step(step(&id, [0.0, 0.0])).await.unwrap();
    let first = read_events(web, &id, 1).await;
    assert_eq!(first[0]["append"], false);
    assert_eq!(first[0]["scene"]["step"], 1);
    assert_eq!(first[0]["scene"]["trail"].as_array().map(Vec::len), Some(2));

    let stepper = Stepper::start(c.clone(), id.clone());
    let events = read_events(web, &id, 3).await;
    stepper.stop().await;
    let later = &events[1];
    assert_eq!(later["append"], true, "{later}");
    let scene_step = later["scene"]["step"].as_u64().unwrap();
    assert!(scene_step > 1, "{later}");
    let new_steps: Vec<u64> = later["scene"]["trail"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["step"].as_u64().unwrap())
        .collect();
    assert_eq!(new_steps.last(), Some(&scene_step));
    assert!(
        new_steps.iter().all(|&s| s > 1),
        "only new samples: {new_steps:?}"
    );
    server.stop().await.unwrap();
}

/// Steps an episode from a background task, a step every few milliseconds, until stopped.
struct Stepper {
    stop: Arc<AtomicBool>,
    handle: tokio::task::JoinHandle<u32>,
}

impl Stepper {
    fn start(mut c: ExplorerClient<Channel>, id: String) -> Stepper {
        let stop = Arc::new(AtomicBool::new(false));
        let flag = Arc::clone(&stop);
        let handle = tokio::spawn(async move {
            let mut steps = 0;
            while !flag.load(Ordering::Relaxed) {
                // An ended episode (the UCAV met the station) just stops advancing.
                if c.step(step(&id, explorer_tests::action(8, 20 + u64::from(steps))))
                    .await
                    .is_err()
                {
                    break;
                }
                steps += 1;
                tokio::time::sleep(Duration::from_millis(5)).await;
            }
            steps
        });
        Stepper { stop, handle }
    }

    async fn stop(self) -> u32 {
        self.stop.store(true, Ordering::Relaxed);
        self.handle.await.expect("the stepper does not panic")
    }
}

/// The Chromium binary, or a failure that says how to install it.
fn chromium() -> PathBuf {
    let path = std::env::var_os("CHROMIUM")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("/usr/bin/chromium"));
    assert!(
        path.exists(),
        "{} not found: the browser test needs headless Chromium; install it with \
         `sudo scripts/setup-browser.sh` (apt-get update && apt-get install -y chromium) \
         or set CHROMIUM=/path/to/chromium",
        path.display()
    );
    path
}

/// Runs headless Chromium on `url` with `args`, in a fresh profile; returns its stdout.
/// Headless Chromium now and then never finishes a run (a screenshot under a virtual-time
/// budget hung about one run in four by hand), so a run gets 30 s and up to three tries.
fn run_chromium(browser: &Path, name: &str, args: &[String], url: &str) -> String {
    for attempt in 1..=3 {
        let profile = temp_dir(&format!("{name}-profile-{attempt}"));
        let out = try_chromium(browser, &profile, args, url);
        let _ = std::fs::remove_dir_all(&profile);
        match out {
            Some(out) => return out,
            None => eprintln!("chromium hung (try {attempt} of 3); killed it"),
        }
    }
    panic!("chromium did not finish in three tries of 30 s");
}

/// One run of Chromium; `None` when it has not finished within 30 s.
fn try_chromium(browser: &Path, profile: &Path, args: &[String], url: &str) -> Option<String> {
    let mut child = Command::new(browser)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--disable-dev-shm-usage",
        ])
        .arg(format!("--user-data-dir={}", profile.display()))
        .args(args)
        .arg(url)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap_or_else(|e| panic!("{} does not start: {e}", browser.display()));
    let mut stdout = child.stdout.take().expect("piped");
    let reader = std::thread::spawn(move || {
        let mut out = String::new();
        let _ = std::io::Read::read_to_string(&mut stdout, &mut out);
        out
    });
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        if let Some(status) = child.try_wait().expect("wait") {
            assert!(status.success(), "chromium failed: {status}");
            break;
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            let _ = child.wait();
            return None;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    Some(reader.join().expect("the reader does not panic"))
}

/// The text of the element with id `id` in a dumped DOM.
fn element_text<'a>(dom: &'a str, id: &str) -> Option<&'a str> {
    let start = dom.find(&format!("id=\"{id}\""))?;
    let rest = &dom[start..];
    let open = rest.find('>')? + 1;
    let close = rest[open..].find('<')?;
    Some(&rest[open..open + close])
}

/// A fresh, empty directory under the system's temporary one.
fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("explorer-web-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("a temporary directory");
    dir
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_page_in_chromium_sees_an_episode_advance_and_screenshots_it() {
    let browser = chromium();
    let (server, web) = web_server().await;
    let mut c = server.client().await;
    let (id, _) = create_episode(&mut c, create(8, 100_000)).await;
    for i in 0..20 {
        c.step(step(&id, explorer_tests::action(8, i)))
            .await
            .unwrap();
    }
    let stepper = Stepper::start(c.clone(), id.clone());
    // Streams of half a second: headless Chromium's virtual time stands still while a request
    // is open, and moves on (by the reconnection delay) between streams.
    let url = format!("http://{web}/?episode={id}&stream_seconds=0.5");

    let dom = {
        let (browser, url) = (browser.clone(), url.clone());
        tokio::task::spawn_blocking(move || {
            run_chromium(
                &browser,
                "dom",
                &["--virtual-time-budget=2000".into(), "--dump-dom".into()],
                &url,
            )
        })
        .await
        .expect("chromium runs")
    };
    let number = |name: &str| -> u64 {
        element_text(&dom, name)
            .and_then(|t| t.trim().parse().ok())
            .unwrap_or_else(|| panic!("a number in #{name} of the page:\n{dom}"))
    };
    let (first, last, updates) = (number("first-step"), number("step"), number("updates"));
    assert!(first >= 20, "the page drew the episode as it was: {first}");
    assert!(
        last > first,
        "the page saw the episode advance: first drawn {first}, last {last}, {updates} updates"
    );
    assert!(updates >= 2, "{updates} updates");

    let shot_dir = temp_dir("shot");
    let shot = shot_dir.join("web-view.png");
    {
        let (browser, url, shot) = (browser.clone(), format!("{url}&live=0"), shot.clone());
        tokio::task::spawn_blocking(move || {
            run_chromium(
                &browser,
                "shot",
                &[
                    // A still (?live=0: one GET of the scene, no event stream): a
                    // screenshot under a virtual-time budget with a stream open hangs most
                    // runs of this Chromium.
                    "--virtual-time-budget=1000".into(),
                    "--window-size=1280,800".into(),
                    "--hide-scrollbars".into(),
                    format!("--screenshot={}", shot.display()),
                ],
                &url,
            );
        })
        .await
        .expect("chromium runs");
    }
    let steps = stepper.stop().await;
    assert!(steps > 0);
    let png = std::fs::read(&shot).expect("chromium wrote the screenshot");
    assert!(png.starts_with(b"\x89PNG\r\n\x1a\n"), "a PNG");
    let decoder = png::Decoder::new(std::io::Cursor::new(&png[..]));
    let info = decoder.read_info().expect("a PNG header").info().clone();
    assert_eq!((info.width, info.height), (1280, 800));
    assert!(
        png.len() > 20_000,
        "a screenshot with content: {} bytes",
        png.len()
    );
    // EXPLORER_WEB_SHOT=path keeps a copy (docs/results/web-view.png was made so).
    if let Some(keep) = std::env::var_os("EXPLORER_WEB_SHOT") {
        std::fs::copy(&shot, keep).expect("copy the screenshot");
    }
    let _ = std::fs::remove_dir_all(shot_dir);
    server.stop().await.unwrap();
}
