//! A session replayed through the daemon's graph (`collect::replay_results`) and its focus
//! results drawn on its video (`vision::annotate::write_annotated_video`): what
//! `tagsight eval --video FILE` is to do, until that command exists.
//!
//! ```sh
//! cargo run --release -- simulate conveyor --out /tmp/conv --duration 20
//! cargo run --release --example annotate_session -- /tmp/conv config/demo.toml /tmp/conv-annotated.avi
//! ```
//!
//! Prints one JSON object: the results by kind and what the writer did.

use std::path::PathBuf;

use anyhow::{bail, Context};
use tagsight::config::Config;
use tagsight::daemon::collect::replay_results;
use tagsight::results::TaskResult;
use tagsight::vision::annotate::write_annotated_video;

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [session, config, out] = args.as_slice() else {
        bail!("usage: annotate_session SESSION_DIR CONFIG OUT.avi");
    };
    let (session, out) = (PathBuf::from(session), PathBuf::from(out));
    let cfg = Config::load(config).with_context(|| format!("loading {config}"))?;
    let collected = replay_results(&session, &cfg)?;
    let count = |f: fn(&TaskResult) -> bool| collected.results.iter().filter(|r| f(r)).count();
    let identities = count(|r| matches!(r, TaskResult::Identity(_)));
    let in_roi = count(|r| matches!(r, TaskResult::Identity(i) if i.in_roi));
    let trajectories = count(|r| matches!(r, TaskResult::Trajectory(_)));
    let stats = write_annotated_video(&session, &collected.results, &out)?;
    println!(
        "{}",
        serde_json::json!({
            "identities": identities,
            "identities_in_roi": in_roi,
            "trajectories": trajectories,
            "video": out,
            "annotate": stats,
        })
    );
    Ok(())
}
