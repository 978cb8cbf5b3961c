//! The HTTP side: the page and its assets, the JSON API and the server-sent event stream.

use std::collections::BTreeMap;
use std::convert::Infallible;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;

use axum::Router;
use axum::extract::{Query, State};
use axum::http::{StatusCode, header};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use futures_util::Stream;
use serde::Deserialize;
use serde_json::{Value, json};
use tokio::sync::{broadcast, watch};

use crate::Shared;

const INDEX_HTML: &str = include_str!("../assets/index.html");
const APP_JS: &str = include_str!("../assets/app.js");
const APP_CSS: &str = include_str!("../assets/app.css");
const UPLOT_JS: &str = include_str!("../assets/uplot/uPlot.iife.min.js");
const UPLOT_CSS: &str = include_str!("../assets/uplot/uPlot.min.css");
const UPLOT_LICENSE: &str = include_str!("../assets/uplot/LICENSE");

/// Serves until `shutdown` turns true; open event streams end then too.
pub(crate) async fn serve(
    listener: std::net::TcpListener,
    shared: Arc<Shared>,
    mut shutdown: watch::Receiver<bool>,
) {
    let listener = match tokio::net::TcpListener::from_std(listener) {
        Ok(listener) => listener,
        Err(err) => {
            tracing::error!("dashboard: the HTTP listener: {err}");
            return;
        }
    };
    let app = router(shared, shutdown.clone());
    let stopped = async move {
        let _ = shutdown.wait_for(|stop| *stop).await;
    };
    if let Err(err) = axum::serve(listener, app)
        .with_graceful_shutdown(stopped)
        .await
    {
        tracing::error!("dashboard: HTTP server: {err}");
    }
}

#[derive(Clone)]
struct AppState {
    shared: Arc<Shared>,
    shutdown: watch::Receiver<bool>,
}

fn router(shared: Arc<Shared>, shutdown: watch::Receiver<bool>) -> Router {
    Router::new()
        .route("/", get(|| asset("text/html; charset=utf-8", INDEX_HTML)))
        .route("/app.js", get(|| asset("text/javascript", APP_JS)))
        .route("/app.css", get(|| asset("text/css", APP_CSS)))
        .route(
            "/uPlot.iife.min.js",
            get(|| asset("text/javascript", UPLOT_JS)),
        )
        .route("/uPlot.min.css", get(|| asset("text/css", UPLOT_CSS)))
        .route("/uPlot-LICENSE", get(|| asset("text/plain", UPLOT_LICENSE)))
        .route("/api/runs", get(runs))
        .route("/api/series", get(series))
        .route("/api/stats", get(stats))
        .route("/api/events", get(events))
        .with_state(AppState { shared, shutdown })
}

async fn asset(content_type: &'static str, body: &'static str) -> Response {
    ([(header::CONTENT_TYPE, content_type)], body).into_response()
}

/// A JSON body that is never cached: every answer is the state now.
fn fresh_json(value: &Value) -> Response {
    (
        [
            (header::CONTENT_TYPE, "application/json"),
            (header::CACHE_CONTROL, "no-store"),
        ],
        value.to_string(),
    )
        .into_response()
}

/// The comparison group of a run: its name without a trailing seed (`-seed-3`, `-seed3`,
/// `-s3` or `-3`), so `lac-s1` and `lac-s2` are two seeds of `lac`.
pub(crate) fn group_of(run: &str) -> &str {
    let Some((stem, last)) = run.rsplit_once('-').filter(|(stem, _)| !stem.is_empty()) else {
        return run;
    };
    let digits = |s: &str| !s.is_empty() && s.bytes().all(|b| b.is_ascii_digit());
    if digits(last) {
        return stem
            .strip_suffix("-seed")
            .filter(|s| !s.is_empty())
            .unwrap_or(stem);
    }
    match last.strip_prefix("seed").or_else(|| last.strip_prefix('s')) {
        Some(n) if digits(n) => stem,
        _ => run,
    }
}

async fn runs(State(state): State<AppState>) -> Response {
    let store = state.shared.store();
    let runs: Vec<Value> = store
        .runs()
        .iter()
        .map(|(name, s)| {
            json!({
                "name": name,
                "group": group_of(name),
                "actors": s.fleet.len(),
                "episodes": s.episode_count(),
                "learner": s.learner.len(),
                "eval": s.eval.len(),
                "force_samples": s.forces.len(),
                "events": s.events.len(),
                "bridge": s.bridge.len(),
                "learner_alive": s.learner_alive,
            })
        })
        .collect();
    fresh_json(&Value::from(runs))
}

#[derive(Deserialize)]
struct SeriesQuery {
    /// Runs by name, comma-separated; every run when absent.
    run: Option<String>,
}

async fn series(State(state): State<AppState>, Query(query): Query<SeriesQuery>) -> Response {
    let store = state.shared.store();
    let wanted: Option<Vec<&str>> = query.run.as_deref().map(|r| r.split(',').collect());
    let mut runs = serde_json::Map::new();
    for (name, s) in store.runs() {
        if wanted.as_ref().is_none_or(|w| w.contains(&name.as_str())) {
            match serde_json::to_value(s) {
                Ok(mut value) => {
                    value["group"] = Value::from(group_of(name));
                    runs.insert(name.clone(), value);
                }
                Err(err) => {
                    return (StatusCode::INTERNAL_SERVER_ERROR, err.to_string()).into_response();
                }
            }
        }
    }
    fresh_json(&json!({ "seq": store.seq(), "runs": runs }))
}

async fn stats(State(state): State<AppState>) -> Response {
    let shared = &state.shared;
    let store = shared.store();
    let counters = store.counters();
    let runs: BTreeMap<&str, usize> = store
        .runs()
        .iter()
        .map(|(name, s)| (name.as_str(), s.episode_count()))
        .collect();
    fresh_json(&json!({
        "seq": store.seq(),
        "received": counters.received,
        "accepted": counters.accepted,
        "dropped": counters.dropped,
        "dropped_total": counters.dropped_total(),
        "episodes_by_run": runs,
        "zenoh_connected": shared.zenoh_connected.load(Ordering::SeqCst),
        "sse_clients": shared.sse_clients.load(Ordering::SeqCst),
        "sse_resyncs": shared.sse_resyncs.load(Ordering::SeqCst),
    }))
}

/// Counts a connected browser for as long as its stream lives.
struct ClientGuard(Arc<Shared>);

impl Drop for ClientGuard {
    fn drop(&mut self) {
        self.0.sse_clients.fetch_sub(1, Ordering::SeqCst);
    }
}

/// How long a browser waits before reconnecting a broken event stream.
const RECONNECT: Duration = Duration::from_secs(1);

struct EventState {
    /// The first event (`hello`, which sets the browser's reconnection delay) is still to send.
    hello: bool,
    updates: broadcast::Receiver<Arc<str>>,
    shutdown: watch::Receiver<bool>,
    _guard: ClientGuard,
}

/// `GET /api/events`: `hello` first, then every accepted update from the moment of connecting. A browser takes a
/// snapshot (`/api/series`) once connected and applies the updates whose `seq` is past the
/// snapshot's; told to `resync` (it fell more than the push channel's capacity behind), it
/// takes a new snapshot.
async fn events(
    State(state): State<AppState>,
) -> Sse<impl Stream<Item = Result<Event, Infallible>>> {
    // Subscribed before the response starts: nothing after the browser's snapshot is missed.
    let updates = state.shared.push.subscribe();
    state.shared.sse_clients.fetch_add(1, Ordering::SeqCst);
    let start = EventState {
        hello: true,
        updates,
        shutdown: state.shutdown.clone(),
        _guard: ClientGuard(Arc::clone(&state.shared)),
    };
    let shared = Arc::clone(&state.shared);
    let stream = futures_util::stream::unfold(start, move |mut s| {
        let shared = Arc::clone(&shared);
        async move {
            if *s.shutdown.borrow() {
                return None;
            }
            if s.hello {
                s.hello = false;
                let hello = Event::default().event("hello").retry(RECONNECT).data("");
                return Some((Ok(hello), s));
            }
            let event = tokio::select! {
                received = s.updates.recv() => match received {
                    Ok(json) => Event::default().event("update").data(&*json),
                    Err(broadcast::error::RecvError::Lagged(missed)) => {
                        shared.sse_resyncs.fetch_add(1, Ordering::SeqCst);
                        Event::default().event("resync").data(missed.to_string())
                    }
                    Err(broadcast::error::RecvError::Closed) => return None,
                },
                _ = s.shutdown.wait_for(|stop| *stop) => return None,
            };
            Some((Ok(event), s))
        }
    });
    Sse::new(stream).keep_alive(KeepAlive::default())
}

#[cfg(test)]
mod tests {
    use super::group_of;

    #[test]
    fn groups_strip_a_trailing_seed_only() {
        for (run, group) in [
            ("lac-s1", "lac"),
            ("lac-seed-12", "lac"),
            ("lac-seed3", "lac"),
            ("td3-2", "td3"),
            ("lac-no-lstm-s4", "lac-no-lstm"),
            ("lac", "lac"),
            ("td3", "td3"),
            ("lac-fixed-imp", "lac-fixed-imp"),
            ("run-sx", "run-sx"),
            ("-3", "-3"),
        ] {
            assert_eq!(group_of(run), group, "{run}");
        }
    }
}
