//! Headless Chromium driven over the Chrome DevTools Protocol, for the live
//! map's browser test: start it, open a page, evaluate JavaScript (promises
//! awaited: the page's own events, no polling), take screenshots, and
//! collect everything the page reports as an error (exceptions,
//! `console.error`, browser log entries of level error).

use std::io::ErrorKind;
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use base64::Engine;
use serde_json::{json, Value};
use tungstenite::{Message, WebSocket};

/// The Chromium binary: `$CHROMIUM`, or Debian's.
pub fn chromium() -> Option<PathBuf> {
    let p = std::env::var_os("CHROMIUM").map(PathBuf::from).unwrap_or_else(|| PathBuf::from("/usr/bin/chromium"));
    p.exists().then_some(p)
}

#[derive(Debug)]
pub struct Browser {
    child: Child,
    ws: WebSocket<TcpStream>,
    session: String,
    next_id: u64,
    /// Errors the page reported so far.
    pub errors: Vec<String>,
    profile: PathBuf,
}

impl Browser {
    /// Start headless Chromium with a fresh profile under `work`, and open
    /// one page of `width` x `height` CSS pixels.
    pub fn start(work: &Path, width: u32, height: u32, deadline: Instant) -> Browser {
        let bin = chromium().expect("chromium is installed (.ci/run installs Debian's package)");
        let profile = work.join("chromium-profile");
        let _ = std::fs::remove_dir_all(&profile);
        std::fs::create_dir_all(&profile).unwrap();
        // The flags a closed network needs (no background connections) and
        // a root user needs (no sandbox).
        let child = Command::new(bin)
            .args([
                "--headless",
                "--no-sandbox",
                "--disable-gpu",
                "--disable-quic",
                "--no-first-run",
                "--disable-background-networking",
                "--disable-component-update",
                "--disable-sync",
                "--remote-debugging-port=0",
                &format!("--user-data-dir={}", profile.display()),
                "about:blank",
            ])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("start chromium");
        // Chromium writes its port and browser endpoint here once it listens.
        let active = profile.join("DevToolsActivePort");
        let (port, path) = super::wait_on_files(&profile, deadline, "chromium's DevTools port", || {
            let text = std::fs::read_to_string(&active).ok()?;
            let mut lines = text.lines();
            Some((lines.next()?.trim().parse::<u16>().ok()?, lines.next()?.trim().to_owned()))
        });
        let stream = TcpStream::connect(("127.0.0.1", port)).expect("connect to DevTools");
        stream.set_read_timeout(Some(Duration::from_millis(500))).unwrap();
        let (ws, _) = tungstenite::client(format!("ws://127.0.0.1:{port}{path}"), stream).expect("DevTools handshake");
        let mut b = Browser { child, ws, session: String::new(), next_id: 0, errors: Vec::new(), profile };
        let target = b.call(None, "Target.createTarget", json!({"url": "about:blank"}), deadline);
        let attached =
            b.call(None, "Target.attachToTarget", json!({"targetId": target["targetId"], "flatten": true}), deadline);
        b.session = attached["sessionId"].as_str().expect("a session").to_owned();
        for domain in ["Runtime.enable", "Log.enable", "Page.enable"] {
            b.page(domain, json!({}), deadline);
        }
        b.page(
            "Emulation.setDeviceMetricsOverride",
            json!({"width": width, "height": height, "deviceScaleFactor": 1, "mobile": false}),
            deadline,
        );
        b
    }

    /// A command to the page's session.
    pub fn page(&mut self, method: &str, params: Value, deadline: Instant) -> Value {
        let session = self.session.clone();
        self.call(Some(&session), method, params, deadline)
    }

    /// Open `url` and wait for its load event.
    pub fn open(&mut self, url: &str, deadline: Instant) {
        self.page("Page.navigate", json!({"url": url}), deadline);
        self.wait_event("Page.loadEventFired", deadline);
    }

    /// Evaluate `expr` in the page, awaiting a promise, and return its value.
    pub fn eval(&mut self, expr: &str, deadline: Instant) -> Value {
        let r = self.page(
            "Runtime.evaluate",
            json!({"expression": expr, "awaitPromise": true, "returnByValue": true}),
            deadline,
        );
        if let Some(e) = r.get("exceptionDetails") {
            panic!("{expr}: threw {e}");
        }
        r["result"]["value"].clone()
    }

    /// A PNG screenshot of the page, written to `out`.
    pub fn screenshot(&mut self, out: &Path, deadline: Instant) -> Vec<u8> {
        let r = self.page("Page.captureScreenshot", json!({"format": "png"}), deadline);
        let png = base64::engine::general_purpose::STANDARD.decode(r["data"].as_str().expect("data")).expect("base64");
        std::fs::write(out, &png).unwrap();
        png
    }

    fn call(&mut self, session: Option<&str>, method: &str, params: Value, deadline: Instant) -> Value {
        self.next_id += 1;
        let id = self.next_id;
        let mut msg = json!({"id": id, "method": method, "params": params});
        if let Some(s) = session {
            msg["sessionId"] = json!(s);
        }
        self.ws.send(Message::text(msg.to_string())).expect("send to DevTools");
        loop {
            let v = self.receive(deadline, method);
            if v["id"] == id {
                if let Some(e) = v.get("error") {
                    panic!("{method}: {e}");
                }
                return v["result"].clone();
            }
        }
    }

    fn wait_event(&mut self, method: &str, deadline: Instant) {
        while self.receive(deadline, method)["method"] != method {}
    }

    /// The next message; page errors are noted on the way.
    fn receive(&mut self, deadline: Instant, what: &str) -> Value {
        loop {
            assert!(Instant::now() < deadline, "{what}: no answer from chromium within the deadline");
            match self.ws.read() {
                Ok(Message::Text(t)) => {
                    let v: Value = serde_json::from_str(&t).expect("DevTools sends JSON");
                    self.note_error(&v);
                    return v;
                }
                Ok(_) => continue,
                // The read timeout: look at the deadline and read again.
                Err(tungstenite::Error::Io(e)) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {}
                Err(e) => panic!("{what}: DevTools connection: {e}"),
            }
        }
    }

    fn note_error(&mut self, v: &Value) {
        let p = &v["params"];
        match v["method"].as_str() {
            Some("Runtime.exceptionThrown") => self.errors.push(format!("exception: {}", p["exceptionDetails"])),
            Some("Runtime.consoleAPICalled") if p["type"] == "error" => {
                self.errors.push(format!("console.error: {}", p["args"]))
            }
            Some("Log.entryAdded") if p["entry"]["level"] == "error" => {
                self.errors.push(format!("log: {}", p["entry"]["text"]))
            }
            _ => {}
        }
    }
}

/// A decoded screenshot: its pixels, to compare with what the page says
/// it drew.
#[derive(Debug)]
pub struct Picture {
    pub width: u32,
    pub height: u32,
    rgba: Vec<u8>,
}

impl Picture {
    /// Decode a PNG screenshot.
    pub fn of(png: &[u8]) -> Picture {
        let mut d = png::Decoder::new(std::io::Cursor::new(png));
        d.set_transformations(png::Transformations::EXPAND);
        let mut reader = d.read_info().expect("a PNG");
        let mut buf = vec![0; reader.output_buffer_size()];
        let info = reader.next_frame(&mut buf).expect("a frame");
        let channels = info.color_type.samples();
        let rgba = buf[..info.buffer_size()]
            .chunks(channels)
            .flat_map(|c| match channels {
                4 => [c[0], c[1], c[2], c[3]],
                3 => [c[0], c[1], c[2], 255],
                _ => [c[0], c[0], c[0], 255],
            })
            .collect();
        Picture { width: info.width, height: info.height, rgba }
    }

    /// The colour at CSS pixel (x, y) (the browser runs at device scale 1).
    pub fn at(&self, x: f64, y: f64) -> [u8; 3] {
        let (x, y) = (x.floor() as u32, y.floor() as u32);
        assert!(
            x < self.width && y < self.height,
            "({x}, {y}) is outside the {}x{} screenshot",
            self.width,
            self.height
        );
        let i = 4 * (y * self.width + x) as usize;
        [self.rgba[i], self.rgba[i + 1], self.rgba[i + 2]]
    }
}

/// `#rrggbb` as bytes.
pub fn hex(c: &str) -> [u8; 3] {
    let c = c.trim_start_matches('#');
    let b = |i: usize| u8::from_str_radix(&c[i..i + 2], 16).unwrap_or_else(|_| panic!("a colour: {c}"));
    [b(0), b(2), b(4)]
}

/// Whether two colours are the same to rounding (2 a channel).
pub fn same_colour(a: [u8; 3], b: [u8; 3]) -> bool {
    a.iter().zip(b).all(|(x, y)| x.abs_diff(y) <= 2)
}

impl Drop for Browser {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
        let _ = std::fs::remove_dir_all(&self.profile);
    }
}
