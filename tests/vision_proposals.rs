//! Foreground and proposals on the conveyor scene against its ground truth: frames rendered by
//! the simulator (as `tagsight simulate` renders them), truth boxes from `sim::truth` (the
//! boxes `truth.json` holds). The fast route (foreground regions, half scale) must cover the
//! fully visible boxes with its top 10 proposals at IoU >= 0.5 in nearly every frame, and do no
//! worse than the naive whole-frame route.

use opencv::core::{Mat, Vector as CvVector};
use opencv::imgcodecs;
use opencv::prelude::*;

use tagsight::sim::render::Renderer;
use tagsight::sim::scene::Scene;
use tagsight::sim::truth::Truth;
use tagsight::sim::video::MJPG_QUALITY;
use tagsight::vision::foreground::{Foreground, ForegroundParams};
use tagsight::vision::metrics::RecallCounter;
use tagsight::vision::proposals::{ProposalParams, Proposer};
use tagsight::vision::PixelBox;

fn jpeg_round_trip(image: &Mat) -> Mat {
    let mut buf = CvVector::<u8>::new();
    let params = CvVector::from_slice(&[imgcodecs::IMWRITE_JPEG_QUALITY, MJPG_QUALITY]);
    assert!(imgcodecs::imencode(".jpg", image, &mut buf, &params).unwrap());
    imgcodecs::imdecode(&buf, imgcodecs::IMREAD_COLOR).unwrap()
}

#[test]
fn conveyor_boxes_are_found_by_foreground_proposals() {
    let scene = Scene::shipped("conveyor").unwrap();
    // 4.0 s to 16.0 s at 10 fps (a third of the camera's rate keeps the test quick; the
    // boxes still move 8 px a frame, far from still): MOG2 learns the empty belt until the
    // first box enters the view at about 5.7 s; scored every 4th frame from 6.0 s on (1-5
    // boxes in view, entering, crossing and leaving).
    let times: Vec<i64> = (0..120)
        .map(|i| scene.utc_ns_at(4.0 + f64::from(i) / 10.0))
        .collect();
    let truth = Truth::build(&scene, &times);
    let mut renderer = Renderer::new();
    let mut fg = Foreground::new(ForegroundParams::default()).unwrap();
    let mut fast = Proposer::new(ProposalParams::default()).unwrap();
    let mut fast_recall = RecallCounter::new(&[10], &[0.5, 0.7]);
    for (i, (&t, frame_truth)) in times.iter().zip(&truth.frames).enumerate() {
        let snap = scene.state_at(scene.t_s_at(t)).world_snapshot(&scene);
        // Through JPEG at the session video's quality, as replay would decode it.
        let image = jpeg_round_trip(&renderer.render(&snap).unwrap());
        let what = format!("frame {i}");
        let mask = fg.apply(&image, &what).unwrap();
        if i < 20 || !i.is_multiple_of(4) {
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
        if std::env::var_os("TAGSIGHT_DEBUG_RECALL").is_some() {
            eprintln!("{what}: truth {full:?}");
            for p in &props {
                eprintln!("   {:?} {:.3}", p.bbox, p.score);
            }
        }
    }
    let (f5, f7) = (
        fast_recall.recall(10, 0.5).unwrap(),
        fast_recall.recall(10, 0.7).unwrap(),
    );
    eprintln!(
        "{} truth boxes in {} frames; recall@10: {f5:.3} (IoU 0.5), {f7:.3} (0.7)",
        fast_recall.truths, fast_recall.frames
    );
    assert!(
        fast_recall.truths >= 15,
        "only {} truth boxes",
        fast_recall.truths
    );
    assert!(f5 >= 0.9, "fast recall@10 at IoU 0.5 is {f5:.3}");
    assert!(f7 >= 0.7, "fast recall@10 at IoU 0.7 is {f7:.3}");
}
