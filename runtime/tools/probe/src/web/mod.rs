//! `probe web`: a live map of a run in the browser. A small HTTP server
//! (axum, on 127.0.0.1 unless told otherwise) serves one page with its
//! script and style embedded in the binary (no CDN, no internet), the
//! network as `/network.json`, the latest state as `/state.json`, and the
//! state as it changes as server-sent events on `/events`. The state comes
//! from [`live::follow`]: read-only probes on the run's topics, on a thread
//! of its own (iceoryx2 nodes stay on the thread that made them).
//!
//! Started before the run, it waits for the run to be set up (its
//! `run.json`: the scenario to draw), then serves at once; the page says
//! "starting" until the run's start, and its clock is the run's from then
//! on.

pub mod live;

use std::net::SocketAddr;
use std::sync::Arc;

use axum::extract::State;
use axum::http::header::{CACHE_CONTROL, CONTENT_TYPE};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::IntoResponse;
use axum::routing::get;
use axum::Router;
use datamule_wire::rundir::RunDir;
use datamule_wire::start;
use tokio_stream::wrappers::WatchStream;
use tokio_stream::StreamExt;

use crate::ProbeError;

const INDEX_HTML: &str = include_str!("assets/index.html");
const APP_JS: &str = include_str!("assets/app.js");
const STYLE_CSS: &str = include_str!("assets/style.css");
const FAVICON_SVG: &str = include_str!("assets/favicon.svg");

#[derive(Clone)]
struct Shared {
    network: Arc<String>,
    state: tokio::sync::watch::Receiver<Arc<String>>,
}

/// Serve the live map of the run at `dir` on `addr` until the process is
/// stopped (SIGINT, SIGTERM); `waiting` is told once if the run is not set
/// up yet, and `ready` the bound address (port 0 picks a free one). After
/// the run ends the page keeps its last state, marked ended, with the
/// summary's counts.
pub fn serve(
    dir: &RunDir,
    addr: SocketAddr,
    waiting: impl FnOnce(),
    ready: impl FnOnce(SocketAddr),
) -> Result<(), ProbeError> {
    let mut waiting = Some(waiting);
    let info = start::watch_until(&dir.root, || match dir.read_info() {
        Ok(info) => Ok::<_, ProbeError>(Some(info)),
        Err(_) => {
            if let Some(w) = waiting.take() {
                w();
            }
            Ok(None)
        }
    })?;
    if !start::run_alive(dir, &info) {
        return Err(ProbeError::Web(format!("the run in {} is not running: nothing to follow", dir.root.display())));
    }
    let (scenario, _) = dir.scenario(&info)?;
    let network = live::network(&scenario.problem, scenario.geo.as_ref(), info.round_minutes).to_string();
    let first = live::starting(datamule_wire::start::Waiting::Starting { ready: 0, children: 0 }).to_string();
    let (tx, rx) = tokio::sync::watch::channel(Arc::new(first));
    // The follower ends when the process is asked to stop; so does the server.
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<Result<(), ProbeError>>();
    let follower = {
        let dir = dir.clone();
        let problem = scenario.problem.clone();
        std::thread::Builder::new()
            .name("probe-web-follow".into())
            .spawn(move || {
                let r = live::follow(&dir, &problem, |state| {
                    tx.send_replace(Arc::new(state.to_string()));
                });
                let _ = stop_tx.send(r);
            })
            .map_err(|e| ProbeError::Web(format!("cannot start the follower thread: {e}")))?
    };
    let shared = Shared { network: Arc::new(network), state: rx };
    let app = Router::new()
        .route("/", get(|| async { ([(CONTENT_TYPE, "text/html; charset=utf-8")], INDEX_HTML) }))
        .route("/app.js", get(|| async { ([(CONTENT_TYPE, "text/javascript; charset=utf-8")], APP_JS) }))
        .route("/style.css", get(|| async { ([(CONTENT_TYPE, "text/css; charset=utf-8")], STYLE_CSS) }))
        .route("/favicon.svg", get(|| async { ([(CONTENT_TYPE, "image/svg+xml")], FAVICON_SVG) }))
        .route("/network.json", get(network_json))
        .route("/state.json", get(state_json))
        .route("/events", get(events))
        .with_state(shared);
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|e| ProbeError::Web(format!("cannot start the server's runtime: {e}")))?;
    let r = rt.block_on(async move {
        let listener = tokio::net::TcpListener::bind(addr)
            .await
            .map_err(|e| ProbeError::Web(format!("cannot listen on {addr}: {e}")))?;
        let bound = listener.local_addr().map_err(|e| ProbeError::Web(e.to_string()))?;
        ready(bound);
        // Not a graceful shutdown: the event streams never end by themselves.
        tokio::select! {
            r = axum::serve(listener, app) => r.map_err(|e| ProbeError::Web(format!("server: {e}"))),
            r = stop_rx => r.unwrap_or(Ok(())),
        }
    });
    // Not joined: when the server fails (the port is taken, say) the
    // follower is still waiting for a signal; the process ends anyway.
    drop(follower);
    r
}

fn json(body: String) -> impl IntoResponse {
    ([(CONTENT_TYPE, "application/json"), (CACHE_CONTROL, "no-store")], body)
}

async fn network_json(State(s): State<Shared>) -> impl IntoResponse {
    json(s.network.as_ref().clone())
}

async fn state_json(State(s): State<Shared>) -> impl IntoResponse {
    json(s.state.borrow().as_ref().clone())
}

async fn events(
    State(s): State<Shared>,
) -> Sse<impl tokio_stream::Stream<Item = Result<Event, std::convert::Infallible>>> {
    let stream = WatchStream::new(s.state).map(|state| Ok(Event::default().data(state.as_str())));
    Sse::new(stream).keep_alive(KeepAlive::default())
}
