//! A minimal WebDriver client for the browser tests: it starts the distribution's `chromedriver`, opens one
//! headless Chromium session and speaks the W3C WebDriver protocol (JSON over HTTP) with plain `TcpStream`s, so
//! the tests need no client library. Every wait is bounded.

use std::io::{Read, Write};
use std::net::{TcpListener, TcpStream};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::{Value, json};

/// The browser binary (`$GPRL_CHROMIUM`, else Debian's `chromium`).
fn chromium() -> PathBuf {
    std::env::var_os("GPRL_CHROMIUM").map_or_else(|| PathBuf::from("/usr/bin/chromium"), PathBuf::from)
}

/// The driver binary (`$GPRL_CHROMEDRIVER`, else Debian's `chromedriver`).
fn chromedriver() -> PathBuf {
    std::env::var_os("GPRL_CHROMEDRIVER").map_or_else(|| PathBuf::from("/usr/bin/chromedriver"), PathBuf::from)
}

/// One headless Chromium session driven through chromedriver; both end when it is dropped.
pub struct Browser {
    /// The chromedriver process.
    driver: Child,
    /// Its port on loopback.
    port: u16,
    /// The session id.
    session: String,
}

impl Browser {
    /// Starts chromedriver and a headless Chromium with a fresh profile in `profile`; `Err` says why the machine
    /// cannot (no browser installed), for the test to skip with that reason.
    pub fn start(profile: &Path) -> Result<Browser, String> {
        let (browser, driver) = (chromium(), chromedriver());
        for (path, what) in [(&browser, "Chromium"), (&driver, "ChromeDriver")] {
            if !path.is_file() {
                return Err(format!(
                    "{what} is not installed at {} (apt-get install chromium chromium-driver, as .ci/run does)",
                    path.display()
                ));
            }
        }
        let port = TcpListener::bind("127.0.0.1:0")
            .and_then(|l| l.local_addr())
            .map_err(|e| format!("no free port: {e}"))?
            .port();
        let child = Command::new(&driver)
            .arg(format!("--port={port}"))
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .map_err(|e| format!("cannot start {}: {e}", driver.display()))?;
        let mut b = Browser {
            driver: child,
            port,
            session: String::new(),
        };
        let deadline = Instant::now() + Duration::from_secs(20);
        while b.call("GET", "/status", None).map(|v| v["value"]["ready"] == true) != Ok(true) {
            assert!(
                Instant::now() < deadline,
                "chromedriver did not become ready on port {port}"
            );
            std::thread::sleep(Duration::from_millis(50));
        }
        let _ = std::fs::remove_dir_all(profile);
        let args = [
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--disable-dev-shm-usage",
            &format!("--user-data-dir={}", profile.display()),
        ];
        let caps = json!({"capabilities": {"alwaysMatch": {
            "browserName": "chrome",
            "goog:chromeOptions": {"binary": browser.display().to_string(), "args": args},
            "goog:loggingPrefs": {"browser": "ALL"},
        }}});
        let created = b.call("POST", "/session", Some(&caps))?;
        b.session = created["value"]["sessionId"]
            .as_str()
            .ok_or_else(|| format!("no session: {created}"))?
            .to_string();
        Ok(b)
    }

    /// One WebDriver command; `Err` for a transport failure or a WebDriver error.
    fn call(&self, method: &str, path: &str, body: Option<&Value>) -> Result<Value, String> {
        let body = body.map(Value::to_string).unwrap_or_default();
        let mut s = TcpStream::connect(("127.0.0.1", self.port)).map_err(|e| e.to_string())?;
        s.set_read_timeout(Some(Duration::from_secs(60)))
            .map_err(|e| e.to_string())?;
        // chromedriver answers HTTP/1.1 only (an HTTP/1.0 request gets nothing), with a Content-Length.
        let request = format!(
            "{method} {path} HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\nContent-Type: application/json\r\nContent-Length: {}\r\n\r\n{body}",
            body.len()
        );
        s.write_all(request.as_bytes()).map_err(|e| e.to_string())?;
        let mut answer = Vec::new();
        let mut buf = [0u8; 65536];
        let json = loop {
            let n = s.read(&mut buf).map_err(|e| e.to_string())?;
            answer.extend_from_slice(&buf[..n]);
            let text = String::from_utf8_lossy(&answer).into_owned();
            if let Some((head, body)) = text.split_once("\r\n\r\n") {
                let length = head
                    .lines()
                    .find_map(|l| {
                        let (k, v) = l.split_once(':')?;
                        k.eq_ignore_ascii_case("content-length")
                            .then(|| v.trim().parse::<usize>().ok())?
                    })
                    .ok_or_else(|| format!("no Content-Length in {head}"))?;
                if body.len() >= length {
                    break body[..length].to_string();
                }
            }
            if n == 0 {
                return Err(format!("{method} {path}: the driver closed the connection: {text}"));
            }
        };
        let json = json.as_str();
        let v: Value = serde_json::from_str(json).map_err(|e| format!("{e}: {json}"))?;
        if v["value"].get("error").is_some() {
            return Err(format!("{method} {path}: {}", v["value"]));
        }
        Ok(v)
    }

    /// A command of this session.
    fn session_call(&self, method: &str, path: &str, body: Value) -> Value {
        let path = format!("/session/{}{path}", self.session);
        self.call(method, &path, Some(&body)).unwrap_or_else(|e| panic!("{e}"))
    }

    /// Opens `url`.
    pub fn goto(&self, url: &str) {
        self.session_call("POST", "/url", json!({ "url": url }));
    }

    /// The value of `script` (a function body ending in `return …`) run in the page.
    pub fn execute(&self, script: &str) -> Value {
        self.session_call("POST", "/execute/sync", json!({"script": script, "args": []}))["value"].clone()
    }

    /// Sets the browser window's outer size in CSS pixels (the page's layout follows its width).
    pub fn set_window(&self, width: u32, height: u32) {
        self.session_call("POST", "/window/rect", json!({"width": width, "height": height}));
    }

    /// A PNG screenshot of the window, written to `path` (for a person to look at the charts; the tests check
    /// what they can in the page itself).
    pub fn screenshot(&self, path: &Path) {
        use base64::Engine;
        let path_of = format!("/session/{}/screenshot", self.session);
        let v = self.call("GET", &path_of, None).unwrap_or_else(|e| panic!("{e}"));
        let png = base64::engine::general_purpose::STANDARD
            .decode(v["value"].as_str().expect("a base64 screenshot"))
            .expect("the screenshot is base64");
        std::fs::write(path, png).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    }

    /// The browser console's entries since the last call (`level`, `message`).
    pub fn logs(&self) -> Vec<Value> {
        let v = self.session_call("POST", "/se/log", json!({"type": "browser"}));
        v["value"].as_array().cloned().unwrap_or_default()
    }
}

impl Drop for Browser {
    fn drop(&mut self) {
        if !self.session.is_empty() {
            let _ = self.call("DELETE", &format!("/session/{}", self.session), None);
        }
        let _ = self.driver.kill();
        let _ = self.driver.wait();
    }
}
