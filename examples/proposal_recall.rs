//! Proposal recall against a simulated session's truth boxes, for the naive route (Edge Boxes
//! over the whole frame, OpenCV's default parameters) and the fast route (foreground regions
//! only, reduced scale, tuned parameters): recall@K at IoU >= 0.5 and >= 0.7.
//!
//! ```sh
//! cargo run --release -- simulate conveyor --out /tmp/conv --duration 20
//! cargo run --release --example proposal_recall -- /tmp/conv [--every 5] [--params FILE]
//! ```
//!
//! Every frame goes through MOG2 (it needs the sequence); proposals are scored on every
//! `--every`-th frame. Counted truth boxes: the objects whose box lies wholly inside the image
//! (`full`), and every object whose clipped box is at least 500 px² (`clipped`). `--params`
//! is a TOML file with optional `[foreground]` and `[proposals]` tables
//! (`tagsight::vision::foreground::ForegroundParams`, `tagsight::vision::proposals::ProposalParams`)
//! for the fast route. Prints one JSON object.

use std::path::PathBuf;

use anyhow::{bail, Context};
use opencv::prelude::*;
use serde::Deserialize;
use tagsight::sim::truth::Truth;
use tagsight::source::replay::video::VideoReader;
use tagsight::vision::foreground::{Foreground, ForegroundParams};
use tagsight::vision::metrics::RecallCounter;
use tagsight::vision::proposals::{EdgeBoxesParams, ProposalParams, Proposer};
use tagsight::vision::PixelBox;

/// The fast route's parameters as a file.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
struct Params {
    foreground: ForegroundParams,
    proposals: ProposalParams,
}

const KS: [usize; 5] = [1, 3, 5, 10, 20];
const IOUS: [f64; 2] = [0.5, 0.7];

fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let mut dir: Option<PathBuf> = None;
    let mut every = 5u64;
    let mut params = Params::default();
    let mut naive = true;
    while let Some(a) = args.next() {
        match a.as_str() {
            "--every" => every = args.next().context("--every N")?.parse()?,
            "--params" => {
                let f = args.next().context("--params FILE")?;
                let text = std::fs::read_to_string(&f).with_context(|| f.clone())?;
                params = toml::from_str(&text).with_context(|| f.clone())?;
            }
            "--no-naive" => naive = false,
            _ if dir.is_none() => dir = Some(PathBuf::from(a)),
            _ => bail!("unexpected argument {a:?}"),
        }
    }
    let dir = dir.context("usage: proposal_recall SESSION_DIR [--every N] [--params FILE]")?;
    if every == 0 {
        bail!("--every must be at least 1");
    }
    let truth = Truth::read(dir.join("truth.json"))?;
    let mut video = VideoReader::open(&dir.join("video.avi"), true)?;
    let mut fg = Foreground::new(params.foreground)?;
    // The naive route: OpenCV's Edge Boxes defaults over the whole frame, same edge map.
    let mut whole = Proposer::new(ProposalParams {
        top_k: 20,
        edge_boxes: EdgeBoxesParams::default(),
        ..ProposalParams::default()
    })?;
    let k_max = *KS.iter().max().unwrap_or(&10);
    let mut fast_params = params.proposals;
    fast_params.top_k = fast_params.top_k.max(k_max);
    let mut fast_k = Proposer::new(fast_params)?;

    let mut counters = [
        ("naive_full", RecallCounter::new(&KS, &IOUS)),
        ("naive_clipped", RecallCounter::new(&KS, &IOUS)),
        ("fast_full", RecallCounter::new(&KS, &IOUS)),
        ("fast_clipped", RecallCounter::new(&KS, &IOUS)),
    ];
    let mut index = 0u64;
    let mut regions = 0u64;
    while let Some(Some(image)) = video.next_image()? {
        let what = format!("frame {index}");
        let mask = fg.apply(&image, &what)?;
        let frame_truth = truth
            .frames
            .get(index as usize)
            .with_context(|| format!("truth.json has no frame {index}"))?;
        if index.is_multiple_of(every) {
            let (w, h) = (f64::from(image.cols()), f64::from(image.rows()));
            let boxes: Vec<PixelBox> = frame_truth
                .objects
                .iter()
                .filter_map(|o| o.bbox.map(PixelBox::from_array))
                .collect();
            let full: Vec<PixelBox> = boxes
                .iter()
                .copied()
                .filter(|b| b.x0 > 0.5 && b.y0 > 0.5 && b.x1 < w - 0.5 && b.y1 < h - 0.5)
                .collect();
            let clipped: Vec<PixelBox> = boxes
                .iter()
                .copied()
                .filter(|b| b.area() >= 500.0)
                .collect();
            if !clipped.is_empty() {
                regions += mask.regions.len() as u64;
                let props = fast_k.in_foreground(&image, &mask, &what)?;
                counters[2].1.add(&full, &props);
                counters[3].1.add(&clipped, &props);
                if naive {
                    let props = whole.whole_frame(&image, &what)?;
                    counters[0].1.add(&full, &props);
                    counters[1].1.add(&clipped, &props);
                }
            }
        }
        index += 1;
    }
    let report: serde_json::Map<String, serde_json::Value> = counters
        .iter()
        .filter(|(name, _)| naive || !name.starts_with("naive"))
        .map(|(name, c)| {
            (
                (*name).to_string(),
                serde_json::json!({
                    "frames": c.frames,
                    "truth_boxes": c.truths,
                    "mean_proposals": if c.frames == 0 { 0.0 } else { c.proposals as f64 / c.frames as f64 },
                    "recall": c.table(),
                }),
            )
        })
        .collect();
    println!(
        "{}",
        serde_json::json!({
            "session": dir,
            "frames_read": index,
            "every": every,
            "mean_regions": if counters[2].1.frames == 0 { 0.0 } else { regions as f64 / counters[2].1.frames as f64 },
            "fast_params": { "foreground": params.foreground, "proposals": params.proposals },
            "routes": report,
        })
    );
    Ok(())
}
