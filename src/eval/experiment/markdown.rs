//! `RESULTS.md` of an experiment run: one table per figure (Fig. 3.18-3.22), our numbers
//! beside the thesis' (Sec. 3.5.4, quoted below with where they come from), and the run's
//! command line, date, machine and wall time. Plain text from [`ExperimentResults`]; no
//! thesis equation.

use std::fmt::Write as _;

use super::{figures, ExperimentResults, Figure, Pooled, Setting, Spread};
use crate::fusion::focus::Method;

/// The line before the generated part of `docs/RESULTS.md`.
pub const BEGIN_MARK: &str = "<!-- experiment:begin (written by tagsight experiment focus) -->";
/// The line after it.
pub const END_MARK: &str = "<!-- experiment:end -->";

/// The thesis' TPR at FPR ≈ 0.1 of Fig. 3.18 (Sec. 3.5.4: "Given a FPR of about 0.1, our
/// system RF-Focus can achieve the TPRs of 0.9167 for H47 tag ... while TagVision, "Tell me
/// what I see" and RSSI-differencing achieve the TPRs of 0.7, 0.7 and 0.176").
pub fn thesis_fig3_18_tpr(m: Method) -> Option<f64> {
    match m {
        Method::RfFocus => Some(0.9167),
        Method::TagVision => Some(0.7),
        Method::TellMeWhatISee => Some(0.7),
        Method::RssiDiff => Some(0.176),
        Method::RfFocusCoherent => None,
    }
}

/// The thesis' mean localisation errors of Fig. 3.19 (Sec. 3.5.4: "5.74%, 8.01%, 31.62%,
/// 14.31% and 51.72% in RF-Focus (H47 tag), RF-Focus (anti-metal tag), TagVision, "Tell me
/// what I see" and RSSI-Differencing"), as fractions.
pub fn thesis_fig3_19_error(m: Method) -> Option<f64> {
    match m {
        Method::RfFocus => Some(0.0574),
        Method::TagVision => Some(0.3162),
        Method::TellMeWhatISee => Some(0.1431),
        Method::RssiDiff => Some(0.5172),
        Method::RfFocusCoherent => None,
    }
}

/// Fig. 3.20 (Sec. 3.5.4: "the TPRs drop from 0.918 for 5 ROI tags to 0.336 for 20 ROI tags
/// ... the average localization error increases from 12.33% for 5 ROI tags to 32.24% for 20"):
/// (TPR, error) of RF-Focus by ROI tags; 10 tags are not quoted.
pub fn thesis_fig3_20(roi_tags: usize) -> (Option<f64>, Option<f64>) {
    match roi_tags {
        5 => (Some(0.918), Some(0.1233)),
        20 => (Some(0.336), Some(0.3224)),
        _ => (None, None),
    }
}

/// Fig. 3.21 (Sec. 3.5.4: "the TPR increases from 0.92 for 10 samples to 0.98 for 50
/// samples, given a FPR of 0.1"): RF-Focus' TPR by N; N = 30 is not quoted there (Fig. 3.18's
/// default, 0.9167, is).
pub fn thesis_fig3_21(samples_n: u32) -> Option<f64> {
    match samples_n {
        10 => Some(0.92),
        50 => Some(0.98),
        _ => None,
    }
}

/// Fig. 3.22, the thesis' words (Sec. 3.5.4; no number is given in the text).
pub const THESIS_FIG3_22: &str = "\"More false-positive reading RFID tags outside the ROI \
slightly decreases our system's recognition accuracy. ... Since the average sampling rate of \
each ROI RFID tag will decrease with more false-positive RFID tags, the time interval between \
successive inventories of the same tag for two RFID reader antennas will accordingly increase. \
Consequently, the multipath RF phase difference between the two antenna readings may be \
magnified.\"";

fn num(v: Option<f64>) -> String {
    v.map_or("–".into(), |x| format!("{x:.3}"))
}

fn pct(v: Option<f64>) -> String {
    v.map_or("–".into(), |x| format!("{:.1} %", 100.0 * x))
}

fn range(s: Option<Spread>) -> String {
    s.map_or("–".into(), |s| format!("{:.2}–{:.2}", s.min, s.max))
}

fn pct_range(s: Option<Spread>) -> String {
    s.map_or("–".into(), |s| {
        format!("{:.0}–{:.0} %", 100.0 * s.min, 100.0 * s.max)
    })
}

fn thesis_num(v: Option<f64>) -> String {
    v.map_or("not in the thesis".into(), |x| format!("{x}"))
}

fn thesis_pct(v: Option<f64>) -> String {
    v.map_or("not in the thesis".into(), |x| {
        format!("{} %", (x * 10000.0).round() / 100.0)
    })
}

fn trials(p: &Pooled) -> String {
    format!("{} / {}", p.positives, p.negatives)
}

/// The heading of a figure's section.
fn title(f: Figure) -> &'static str {
    match f {
        Figure::Fig3_18 => {
            "ROI tag recognition, default setup (K = 5, N = 30, 10 false-positive tags)"
        }
        Figure::Fig3_19 => "ROI tag localisation error, default setup",
        Figure::Fig3_20 => "number of ROI tags (N = 10)",
        Figure::Fig3_21 => "fusion samples per decision N (K = 5)",
        Figure::Fig3_22 => "false-positive tags (K = 5, N = 30)",
    }
}

/// The generated part: run information and one table per figure, with links to the figures'
/// PNGs under `figures_dir` (relative to the markdown file).
pub fn results_markdown(r: &ExperimentResults, figures_dir: &str) -> String {
    let mut s = String::new();
    let run = &r.run;
    let _ = writeln!(s, "Run: `{}`  ", run.command);
    let _ = writeln!(
        s,
        "{} UTC, {} build, {}; wall time {:.0} s ({:.0} s simulating, {:.0} s replaying and evaluating).  ",
        run.date_utc, run.profile, run.machine, run.wall_s, run.simulate_s, run.evaluate_s
    );
    let _ = writeln!(
        s,
        "Seeds {:?}, {} s per session, {} sessions. TPR is read at FPR ≤ 0.1 on the ROC of \
         all seeds' trials pooled; \"seeds\" is the min–max of the per-seed values. \"with \
         misses\" counts every ROI tag that never got a positive trial as one more undetected \
         positive. Trials = positive / negative N-sample segments, all seeds.",
        r.plan.seeds,
        r.plan.duration_s,
        r.sessions.len()
    );
    s.push('\n');
    for plan in figures() {
        let f = plan.figure;
        let _ = writeln!(s, "### Fig. {}: {}\n", f.number(), title(f));
        let _ = writeln!(
            s,
            "![Fig. {}]({figures_dir}/{})\n",
            f.number(),
            f.file_name()
        );
        match plan.figure {
            Figure::Fig3_18 => {
                s.push_str("| method | TPR @ FPR 0.1 | seeds | with misses | AUC | trials | thesis TPR |\n|---|---|---|---|---|---|---|\n");
                for m in &plan.methods {
                    if let Some(p) = plan.settings.first().and_then(|st| r.cell(st, *m)) {
                        let _ = writeln!(
                            s,
                            "| {} | {} | {} | {} | {} | {} | {} |",
                            m.name(),
                            num(p.tpr_at_fpr_0_1),
                            range(p.tpr_spread),
                            num(p.tpr_at_fpr_0_1_with_misses),
                            num(p.auc),
                            trials(p),
                            thesis_num(thesis_fig3_18_tpr(*m)),
                        );
                    }
                }
            }
            Figure::Fig3_19 => {
                s.push_str("| method | mean Error_P | seeds | positive trials | thesis |\n|---|---|---|---|---|\n");
                for m in &plan.methods {
                    if let Some(p) = plan.settings.first().and_then(|st| r.cell(st, *m)) {
                        let _ = writeln!(
                            s,
                            "| {} | {} | {} | {} | {} |",
                            m.name(),
                            pct(p.localization_error),
                            pct_range(p.localization_error_spread),
                            p.localization_errors.len(),
                            thesis_pct(thesis_fig3_19_error(*m)),
                        );
                    }
                }
            }
            Figure::Fig3_20 => {
                s.push_str("| ROI tags | proposals | method | TPR @ FPR 0.1 | seeds | with misses | mean Error_P | trials | thesis TPR | thesis Error_P |\n|---|---|---|---|---|---|---|---|---|---|\n");
                for st in &plan.settings {
                    for m in &plan.methods {
                        if let Some(p) = r.cell(st, *m) {
                            let (tt, te) = if *m == Method::RfFocus {
                                thesis_fig3_20(st.variant.roi_objects)
                            } else {
                                (None, None)
                            };
                            let _ = writeln!(
                                s,
                                "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
                                st.variant.roi_objects,
                                st.top_k,
                                m.name(),
                                num(p.tpr_at_fpr_0_1),
                                range(p.tpr_spread),
                                num(p.tpr_at_fpr_0_1_with_misses),
                                pct(p.localization_error),
                                trials(p),
                                thesis_num(tt),
                                thesis_pct(te),
                            );
                        }
                    }
                }
            }
            Figure::Fig3_21 => {
                s.push_str("| N | method | TPR @ FPR 0.1 | seeds | with misses | AUC | trials | thesis TPR |\n|---|---|---|---|---|---|---|---|\n");
                setting_rows(&mut s, r, &plan.settings, &plan.methods, |st, m| {
                    (
                        st.samples_n.to_string(),
                        if m == Method::RfFocus {
                            thesis_num(thesis_fig3_21(st.samples_n))
                        } else {
                            thesis_num(None)
                        },
                    )
                });
            }
            Figure::Fig3_22 => {
                s.push_str("| false-positive tags | method | TPR @ FPR 0.1 | seeds | with misses | AUC | trials | thesis |\n|---|---|---|---|---|---|---|---|\n");
                setting_rows(&mut s, r, &plan.settings, &plan.methods, |st, m| {
                    (
                        st.variant.false_positive_tags.to_string(),
                        if m == Method::RfFocus {
                            "\"slightly decreases\" (below)".into()
                        } else {
                            thesis_num(None)
                        },
                    )
                });
                let _ = writeln!(s, "\nThe thesis on Fig. 3.22: {THESIS_FIG3_22}");
            }
        }
        s.push('\n');
    }
    s
}

fn setting_rows(
    s: &mut String,
    r: &ExperimentResults,
    settings: &[Setting],
    methods: &[Method],
    label: impl Fn(&Setting, Method) -> (String, String),
) {
    for st in settings {
        for m in methods {
            if let Some(p) = r.cell(st, *m) {
                let (x, thesis) = label(st, *m);
                let _ = writeln!(
                    s,
                    "| {x} | {} | {} | {} | {} | {} | {} | {thesis} |",
                    m.name(),
                    num(p.tpr_at_fpr_0_1),
                    range(p.tpr_spread),
                    num(p.tpr_at_fpr_0_1_with_misses),
                    num(p.auc),
                    trials(p),
                );
            }
        }
    }
}

/// `doc` with the text between [`BEGIN_MARK`] and [`END_MARK`] replaced by `generated`; a
/// document without both marks gets them, with `generated`, appended.
pub fn splice_generated(doc: &str, generated: &str) -> String {
    splice_between(doc, BEGIN_MARK, END_MARK, generated)
}

/// `doc` with the text between the lines `begin` and `end` replaced by `generated` (the marks
/// kept), or with a marked block appended when the marks are absent or out of order.
pub fn splice_between(doc: &str, begin: &str, end: &str, generated: &str) -> String {
    let block = format!("{begin}\n{}\n{end}", generated.trim_end());
    match (doc.find(begin), doc.find(end)) {
        (Some(b), Some(e)) if b < e => {
            let head = doc.get(..b).unwrap_or("");
            let tail = doc.get(e + end.len()..).unwrap_or("");
            format!("{head}{block}{tail}")
        }
        _ => {
            let mut out = doc.trim_end().to_owned();
            if !out.is_empty() {
                out.push_str("\n\n");
            }
            out.push_str(&block);
            out.push('\n');
            out
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_generated_block_replaces_only_what_is_between_the_marks() {
        let doc =
            format!("# Title\n\nprose\n\n{BEGIN_MARK}\nold table\n{END_MARK}\n\nmore prose\n");
        let out = splice_generated(&doc, "new table\n");
        assert_eq!(
            out,
            format!("# Title\n\nprose\n\n{BEGIN_MARK}\nnew table\n{END_MARK}\n\nmore prose\n")
        );
        let fresh = splice_generated("# Title\n", "t");
        assert_eq!(fresh, format!("# Title\n\n{BEGIN_MARK}\nt\n{END_MARK}\n"));
        assert_eq!(splice_generated(&out, "new table\n"), out, "idempotent");
    }

    #[test]
    fn the_thesis_numbers_are_the_quoted_ones() {
        assert_eq!(thesis_fig3_18_tpr(Method::RfFocus), Some(0.9167));
        assert_eq!(thesis_fig3_18_tpr(Method::RssiDiff), Some(0.176));
        assert_eq!(
            thesis_pct(thesis_fig3_19_error(Method::TagVision)),
            "31.62 %"
        );
        assert_eq!(thesis_fig3_20(20), (Some(0.336), Some(0.3224)));
        assert_eq!(thesis_fig3_21(30), None);
    }
}
