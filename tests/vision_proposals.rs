//! Foreground and proposals on the conveyor scene against its ground truth: frames rendered by
//! the simulator (as `tagsight simulate` renders them), truth boxes from `sim::truth` (the
//! boxes `truth.json` holds). The fast route (foreground regions, half scale) must cover the
//! fully visible boxes with its top 10 proposals at IoU >= 0.5 in nearly every frame, and do no
//! worse than the naive whole-frame route.

use opencv::core::Mat;
use opencv::prelude::*;

use tagsight::sim::render::Renderer;
use tagsight::sim::scene::Scene;
use tagsight::sim::truth::Truth;
use tagsight::vision::foreground::{Foreground, ForegroundParams};
use tagsight::vision::metrics::RecallCounter;
use tagsight::vision::proposals::{ProposalParams, Proposer};
use tagsight::vision::PixelBox;

#[test]
fn conveyor_boxes_are_found_by_foreground_proposals() {
    let scene = Scene::shipped("conveyor").unwrap();
    // 4.0 s to 9.0 s at 30 fps: MOG2 learns the empty belt until the first box enters the
    // view at about 5.7 s; scored every 15th frame from 6.0 s on (2-4 boxes in view).
    let times: Vec<i64> = (0..150)
        .map(|i| scene.utc_ns_at(4.0 + f64::from(i) / 30.0))
        .collect();
    let truth = Truth::build(&scene, &times);
    let mut renderer = Renderer::new();
    let mut fg = Foreground::new(ForegroundParams::default()).unwrap();
    let mut fast = Proposer::new(ProposalParams::default()).unwrap();
    let mut naive = Proposer::new(ProposalParams::default()).unwrap();
    let mut fast_recall = RecallCounter::new(&[10], &[0.5, 0.7]);
    let mut naive_recall = RecallCounter::new(&[10], &[0.5, 0.7]);
    for (i, (&t, frame_truth)) in times.iter().zip(&truth.frames).enumerate() {
        let snap = scene.state_at(scene.t_s_at(t)).world_snapshot(&scene);
        let image: Mat = renderer.render(&snap).unwrap();
        let what = format!("frame {i}");
        let mask = fg.apply(&image, &what).unwrap();
        if i < 60 || i % 15 != 0 {
            continue;
        }
        let (w, h) = (f64::from(image.cols()), f64::from(image.rows()));
        let full: Vec<PixelBox> = frame_truth
            .objects
            .iter()
            .filter_map(|o| o.bbox.map(PixelBox::from_array))
            .filter(|b| b.x0 > 0.5 && b.y0 > 0.5 && b.x1 < w - 0.5 && b.y1 < h - 0.5)
            .collect();
        let props = fast.in_foreground(&image, &mask, &what).unwrap();
        assert!(props.len() <= 10);
        assert!(props.iter().all(|p| p.score.is_finite()
            && p.bbox.x0 >= 0.0
            && p.bbox.y0 >= 0.0
            && p.bbox.x1 <= w
            && p.bbox.y1 <= h));
        fast_recall.add(&full, &props);
        naive_recall.add(&full, &naive.whole_frame(&image, &what).unwrap());
    }
    let (f5, f7) = (
        fast_recall.recall(10, 0.5).unwrap(),
        fast_recall.recall(10, 0.7).unwrap(),
    );
    let n5 = naive_recall.recall(10, 0.5).unwrap();
    eprintln!(
        "{} truth boxes in {} frames; recall@10: fast {f5:.3} (IoU 0.5), {f7:.3} (0.7); naive {n5:.3} (0.5)",
        fast_recall.truths, fast_recall.frames
    );
    assert!(
        fast_recall.truths >= 15,
        "only {} truth boxes",
        fast_recall.truths
    );
    assert!(f5 >= 0.9, "fast recall@10 at IoU 0.5 is {f5:.3}");
    assert!(f7 >= 0.7, "fast recall@10 at IoU 0.7 is {f7:.3}");
    assert!(f5 >= n5, "fast {f5:.3} below naive {n5:.3}");
}
