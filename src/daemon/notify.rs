//! systemd integration (`systemd/tagsight.service`, Type=notify): READY when the graph runs,
//! STATUS lines, STOPPING on shutdown, and watchdog pings that only go out while the graph is
//! alive (the sync actor's heartbeat moves), so a wedged daemon is restarted by systemd
//! rather than pinged forever by a healthy timer. Outside systemd (no `NOTIFY_SOCKET`) every
//! call is a no-op.

use std::time::Duration;

/// The service manager's watchdog interval, when it set one (`WATCHDOG_USEC`).
pub fn watchdog_interval() -> Option<Duration> {
    sd_notify::watchdog_enabled()
}

/// Tells the service manager the daemon is up.
pub fn ready() {
    send(&[sd_notify::NotifyState::Ready]);
}

/// Tells the service manager the daemon is stopping.
pub fn stopping() {
    send(&[sd_notify::NotifyState::Stopping]);
}

/// Tells the service manager the daemon is reloading (SIGHUP), then done.
pub fn reloading(done: bool) {
    if done {
        send(&[sd_notify::NotifyState::Ready]);
    } else {
        send(&[
            sd_notify::NotifyState::Reloading,
            sd_notify::NotifyState::monotonic_usec_now()
                .unwrap_or(sd_notify::NotifyState::Reloading),
        ]);
    }
}

/// A one-line status for `systemctl status`.
pub fn status_line(line: &str) {
    send(&[sd_notify::NotifyState::Status(line)]);
}

/// Pings the watchdog.
pub fn watchdog_ping() {
    send(&[sd_notify::NotifyState::Watchdog]);
}

fn send(states: &[sd_notify::NotifyState<'_>]) {
    if let Err(e) = sd_notify::notify(states) {
        tracing::debug!(error = %e, "sd_notify failed");
    }
}

/// Whether to ping the watchdog now: the heartbeat moved since the last check.
pub fn alive(last_heartbeat: &mut u64, heartbeat: u64) -> bool {
    let moved = heartbeat != *last_heartbeat;
    *last_heartbeat = heartbeat;
    moved
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_stuck_heartbeat_stops_the_pings() {
        let mut last = 0;
        assert!(alive(&mut last, 5));
        assert!(!alive(&mut last, 5));
        assert!(alive(&mut last, 6));
    }
}
