//! How many tag reads per second a reader (`tagsight emulate`, or a real R420) delivers to a
//! client that keeps up: one `llrp::client::Session`, reports decoded on the fast path, nothing
//! printed per read, so the client is not what limits the rate (unlike `tagsight inventory`,
//! which formats a JSON line per read). Used for the 10,000-tag figures in docs/BENCHMARKS.md.
//!
//! ```text
//! cargo run --release --example emulator_throughput -- ADDR SECS [ANTENNA,...]
//! ```
//!
//! Prints one JSON line: reads, seconds, reads_per_s, distinct EPCs, decode errors, and how
//! long the clean stop (STOP_ROSPEC, DELETE_ROSPEC, CLOSE_CONNECTION) took.

use std::collections::HashSet;
use std::time::Duration;

use tokio::time::Instant;

use llrp::client::{ClientConfig, InventorySettings, Session};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (Some(addr), Some(secs)) = (args.first(), args.get(1)) else {
        eprintln!("usage: emulator_throughput ADDR SECS [ANTENNA,...]");
        std::process::exit(2);
    };
    let secs: f64 = secs.parse().expect("SECS: a number");
    let antennas: Vec<u16> = args
        .get(2)
        .map(|a| a.split(',').map(|n| n.parse().expect("antenna")).collect())
        .unwrap_or_default();
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .expect("runtime");
    rt.block_on(async {
        let mut cfg = ClientConfig::new(addr.clone());
        cfg.inventory = InventorySettings {
            antennas,
            ..InventorySettings::default()
        };
        let mut s = Session::start(&cfg, None).await.expect("session");
        let t0 = Instant::now();
        let end = Instant::now() + Duration::from_secs_f64(secs);
        let mut reads = Vec::new();
        let mut total = 0u64;
        let mut epcs = HashSet::new();
        // The deadline is checked every report: a timeout around a future that is always ready
        // would never fire.
        while Instant::now() < end {
            let Ok(r) = tokio::time::timeout_at(end, s.next_reads(&mut reads)).await else {
                break;
            };
            r.expect("reads");
            total += reads.len() as u64;
            for r in reads.drain(..) {
                epcs.insert(r.epc);
            }
        }
        let took = t0.elapsed().as_secs_f64();
        let decode_errors = s.decode_errors();
        let t1 = Instant::now();
        s.stop().await.expect("clean stop");
        let summary = serde_json::json!({
            "reads": total,
            "seconds": took,
            "reads_per_s": (total as f64 / took).round(),
            "distinct_epcs": epcs.len(),
            "decode_errors": decode_errors,
            "stop_ms": t1.elapsed().as_secs_f64() * 1e3,
        });
        println!("{summary}");
    });
}
