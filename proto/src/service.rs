//! What both daemons do as system services: stop on SIGTERM or SIGINT, and
//! tell systemd (`Type=notify`) that they are ready, alive (watchdog) or
//! stopping.

pub use sd_notify::NotifyState;

/// Waits for SIGTERM or SIGINT (Ctrl-C alone where the handlers cannot be
/// installed).
pub async fn signals() {
    use tokio::signal::unix::{signal, SignalKind};
    match (
        signal(SignalKind::terminate()),
        signal(SignalKind::interrupt()),
    ) {
        (Ok(mut t), Ok(mut i)) => {
            tokio::select! {
                _ = t.recv() => {},
                _ = i.recv() => {},
            }
        }
        _ => {
            let _ = tokio::signal::ctrl_c().await;
        }
    }
}

/// Tells systemd (when started by it, `NOTIFY_SOCKET` set) how the service
/// is; a no-op otherwise. A failure is logged at debug level: the service
/// goes on (systemd's own timeout is what acts on a missing ping).
pub fn notify(state: &[NotifyState<'_>]) {
    if std::env::var_os("NOTIFY_SOCKET").is_some() {
        if let Err(e) = sd_notify::notify(false, state) {
            tracing::debug!(error = %e, "sd_notify failed");
        }
    }
}
