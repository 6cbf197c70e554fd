//! `tagsight subscribe SERVICE [--prefix P] [--count N] [--timeout SECS]`: reads one of the
//! daemon's iceoryx2 services and prints one JSON line per sample on stdout (decoded from the
//! payload, EPCs as hex: the shape `docs/IPC.md` gives), until N samples, the timeout, or
//! SIGINT/SIGTERM.
//!
//! It waits for the service to appear (a subscriber never creates one). Samples that do not
//! decode are reported on stderr and skipped.

use std::io::{self, Write};
use std::time::Duration;

use iceoryx2::node::NodeWaitFailure;
use iceoryx2::prelude::*;

use super::CliError;
use crate::publish::{AnySubscriber, PayloadKind, PublishError, DEFAULT_PREFIX};
use crate::source::replay::{Clock, MonotonicClock};

/// How long the loop sleeps between polls of the subscriber: bounds the added latency.
const POLL: Duration = Duration::from_millis(1);
/// How often a missing service is looked for again.
const RETRY_OPEN: Duration = Duration::from_millis(100);

/// Arguments of `tagsight subscribe`.
#[derive(Debug, Clone, clap::Args)]
pub struct SubscribeArgs {
    /// The service: reads, identities, trajectories, positions, orientations, status or
    /// roi_events.
    #[arg(value_parser = parse_service)]
    pub service: PayloadKind,
    /// The daemon's service prefix.
    #[arg(long, default_value = DEFAULT_PREFIX)]
    pub prefix: String,
    /// End after this many samples.
    #[arg(long, value_name = "N")]
    pub count: Option<u64>,
    /// End after this many seconds (waiting for the service included). With --count, ending
    /// by the timeout before N samples is an error.
    #[arg(long, value_name = "SECS", value_parser = parse_secs)]
    pub timeout: Option<Duration>,
}

fn parse_service(s: &str) -> Result<PayloadKind, String> {
    PayloadKind::from_service(s).ok_or_else(|| {
        let names: Vec<&str> = PayloadKind::ALL.iter().map(|k| k.service()).collect();
        format!("unknown service {s:?}; one of: {}", names.join(", "))
    })
}

fn parse_secs(s: &str) -> Result<Duration, String> {
    let v: f64 = s.parse().map_err(|e| format!("{s:?}: {e}"))?;
    Duration::try_from_secs_f64(v).map_err(|e| format!("{s:?}: {e}"))
}

/// Why the loop ended.
enum End {
    Count,
    Timeout,
    Signal,
    ConsumerGone,
}

/// Runs the command.
///
/// # Errors
/// The node or the subscriber could not be created; the timeout came before `--count`
/// samples; stdout failed.
pub fn run(args: &SubscribeArgs) -> Result<(), CliError> {
    // iceoryx2 warns on stderr when no config file exists; IOX2_LOG_LEVEL=Warn shows it.
    set_log_level_from_env_or(LogLevel::Error);
    let node = NodeBuilder::new()
        .signal_handling_mode(SignalHandlingMode::HandleTerminationRequests)
        .create::<ipc::Service>()
        .map_err(|error| {
            CliError::Publish(PublishError::Node {
                name: "(unnamed subscriber)".into(),
                error,
            })
        })?;
    let clock = MonotonicClock::new();
    let timed_out = |c: &MonotonicClock| {
        args.timeout
            .is_some_and(|t| u128::from(c.now_ns()) >= t.as_nanos())
    };

    let mut waiting_logged = false;
    let subscriber = loop {
        match AnySubscriber::open(&node, &args.prefix, args.service) {
            Ok(s) => break Some(s),
            Err(e) if AnySubscriber::is_not_there_yet(&e) => {
                if !waiting_logged {
                    tracing::debug!("not there yet: {e}");
                    tracing::info!(
                        service = %crate::publish::service_name(&args.prefix, args.service),
                        "waiting for the daemon to offer the service"
                    );
                    waiting_logged = true;
                }
            }
            Err(e) => return Err(e.into()),
        }
        if timed_out(&clock) || stop_requested(&node, RETRY_OPEN) {
            break None;
        }
    };
    let Some(subscriber) = subscriber else {
        return finish(
            args,
            0,
            if timed_out(&clock) {
                End::Timeout
            } else {
                End::Signal
            },
        );
    };
    tracing::info!(service = subscriber.service(), "subscribed");

    let mut out = io::stdout().lock();
    let mut received: u64 = 0;
    let end = 'outer: loop {
        loop {
            if args.count.is_some_and(|n| received >= n) {
                break 'outer End::Count;
            }
            match subscriber.receive() {
                Ok(Some(sample)) => {
                    received += 1;
                    let line = format!("{}\n", sample.json);
                    match out.write_all(line.as_bytes()).and_then(|()| out.flush()) {
                        Ok(()) => {}
                        Err(e) if e.kind() == io::ErrorKind::BrokenPipe => {
                            break 'outer End::ConsumerGone
                        }
                        Err(e) => return Err(CliError::Output(e)),
                    }
                }
                Ok(None) => break,
                Err(e @ PublishError::Decode { .. }) => tracing::warn!("skipped: {e}"),
                Err(e) => return Err(e.into()),
            }
        }
        if timed_out(&clock) {
            break End::Timeout;
        }
        if stop_requested(&node, POLL) {
            break End::Signal;
        }
    };
    finish(args, received, end)
}

/// Waits `cycle` on `node`; true when SIGINT/SIGTERM asked the process to stop. Any other
/// signal that cuts the sleep short (SIGCONT after Ctrl-Z and `fg`, SIGWINCH, ...) is not a
/// stop: iceoryx2 reports it as `Interrupt`, and the next wait says whether a termination
/// request came with it.
fn stop_requested(node: &Node<ipc::Service>, cycle: Duration) -> bool {
    match node.wait(cycle) {
        Ok(()) => false,
        Err(NodeWaitFailure::Interrupt) => false,
        Err(NodeWaitFailure::TerminationRequest) => true,
    }
}

fn finish(args: &SubscribeArgs, received: u64, end: End) -> Result<(), CliError> {
    match (end, args.count) {
        (End::Timeout, Some(n)) if received < n => Err(CliError::SubscribeTimeout {
            service: crate::publish::service_name(&args.prefix, args.service),
            received,
            wanted: n,
            secs: args.timeout.map_or(0.0, |t| t.as_secs_f64()),
        }),
        (End::Signal, Some(n)) if received < n => Err(CliError::SubscribeStopped {
            service: crate::publish::service_name(&args.prefix, args.service),
            received,
            wanted: n,
        }),
        (End::Signal, _) => {
            tracing::info!(received, "stopped by a signal");
            Ok(())
        }
        _ => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn service_names_parse_and_a_wrong_one_lists_the_choices() {
        assert_eq!(parse_service("status"), Ok(PayloadKind::Status));
        let e = parse_service("statuses").unwrap_err();
        assert!(e.contains(
            "reads, identities, trajectories, positions, orientations, status, roi_events"
        ));
    }

    #[test]
    fn timeout_takes_fractions_and_refuses_negatives() {
        assert_eq!(parse_secs("0.5"), Ok(Duration::from_millis(500)));
        assert!(parse_secs("-1").is_err());
        assert!(parse_secs("soon").is_err());
    }
}
