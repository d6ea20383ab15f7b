//! The live web view (`explorer-server serve --web-addr`): one static page that lists the
//! episodes the server holds, draws one of them live in a canvas as its states stream in
//! (Server-Sent Events), and replays the recorded trajectory of an ended one.
//!
//! - `routes`: the HTTP routes and their JSON; every failure is a JSON error, never a panic.
//! - `live`: what the event stream sends (the state now and the trajectory's new samples).
//! - `page/index.html`: the page, vanilla JavaScript, embedded in the binary.
//!
//! It reads episodes without touching them, so watching an episode does not keep it from
//! being evicted, and it draws nothing on the server: the page draws the JSON [`Scene`]s.
//!
//! [`Scene`]: crate::render::Scene

mod live;
mod routes;

use std::sync::Arc;

use tokio::net::TcpListener;

use tokio::sync::watch;

use crate::service::EpisodeTable;

pub use live::{Update, Watch};
pub use routes::{router, EVENT_PERIOD};

/// The page, as served at `/`.
pub const INDEX_HTML: &str = include_str!("page/index.html");

/// What the web view reads: the server's episodes, and whether the server drains.
#[derive(Debug, Clone)]
pub struct WebState {
    /// The episodes, read without touching them.
    pub table: Arc<EpisodeTable>,
    /// Becomes true when the server starts to drain; the view stops with it.
    pub draining: watch::Receiver<bool>,
}

/// Serves the web view of `state` on `listener` until the server drains.
pub async fn serve_web(listener: TcpListener, state: WebState) -> std::io::Result<()> {
    let mut draining = state.draining.clone();
    let app = router(Arc::new(state));
    axum::serve(listener, app)
        .with_graceful_shutdown(async move {
            let _ = draining.wait_for(|d| *d).await;
        })
        .await
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::colors;

    #[test]
    fn the_page_draws_with_the_renderers_colours() {
        for (name, c) in [
            ("UCAV", colors::UCAV),
            ("UCAV_TRAIL", colors::UCAV_TRAIL),
            ("TRAIL_TRACKED", colors::TRAIL_TRACKED),
            ("STATION", colors::STATION),
            ("TRACKED", colors::TRACKED),
            ("SEARCHING", colors::SEARCHING),
            ("MAP_BG", colors::MAP_BG),
            ("PANEL_BG", colors::PANEL_BG),
            ("DESTROYED", colors::DESTROYED),
            ("TIMEOUT", colors::TIMEOUT),
        ] {
            let hex = format!("{name}: \"#{:02x}{:02x}{:02x}\"", c.r, c.g, c.b);
            assert!(INDEX_HTML.contains(&hex), "the page should define {hex}");
        }
    }
}
