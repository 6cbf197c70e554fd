//! [`SimField`]: the tag field the emulated R420 inventories during a simulation. It joins the
//! Gen2 scheduler ([`super::schedule`]: who is singulated when, on which port and channel) and
//! the RF channel ([`super::channel`]: whether the link closes, and what phase, RSSI and Doppler
//! the reader reports) over a world that moves ([`RfWorld`]: where antennas, tags, reflectors
//! and obstacles are at time t).
//!
//! Time: the emulator asks for the reads in (from, to] on the reader clock (µs since the Unix
//! epoch); the scheduler works in µs since the session start.

use std::collections::BTreeMap;

use nalgebra::Vector3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use llrp::emulator::{FieldContext, FieldRead, TagField};

use super::channel::{
    self, Antenna, Obstacle, PlanarReflector, ReaderMode, Reflector, ReportModel, Tag,
};
use super::schedule::{HopPlan, ReaderConfig, Scheduler, SearchMode, Session};

/// One tag as the RF side sees it at an instant.
#[derive(Debug, Clone)]
pub struct RfTag {
    /// EPC bytes.
    pub epc: Vec<u8>,
    /// Position, orientation, electrical model.
    pub tag: Tag,
    /// Velocity, m/s (for Doppler).
    pub velocity: Vector3<f64>,
    /// Whether the tag exists at this instant (objects enter and leave the belt).
    pub present: bool,
    /// The other tag of its two-tag array (thesis ch. 5), whose mutual coupling changes this
    /// tag's channel, and the coupling ([`TagCoupling`]).
    pub neighbour: Option<usize>,
    /// How the neighbour changes this tag's channel (with `neighbour`).
    pub coupling: Option<TagCoupling>,
}

/// A tag's place in its array's coupling ([`super::array_coupling`]).
#[derive(Debug, Clone)]
pub struct TagCoupling {
    /// The array's NEC2 terms.
    pub array: std::sync::Arc<super::array_coupling::ArrayCoupling>,
    /// 0 for the array's first tag (at −D/2 on its x), 1 for the second.
    pub index: usize,
    /// Array-to-world rotation (x from the first tag to the second, y along the dipoles).
    pub array_to_world: nalgebra::UnitQuaternion<f64>,
}

/// The RF world at one instant.
#[derive(Debug, Clone, Default)]
pub struct RfSnapshot {
    /// Antennas by port.
    pub antennas: BTreeMap<u16, Antenna>,
    /// Tags, always in the same order (index = tag number for the scheduler).
    pub tags: Vec<RfTag>,
    /// Point reflectors (thesis Eq. 3.1's W_i).
    pub reflectors: Vec<Reflector>,
    /// Flat reflectors (walls, floors): each adds a reflector at its specular point per
    /// antenna–tag pair ([`channel::specular_point`]).
    pub walls: Vec<PlanarReflector>,
    /// NLOS obstacles (thesis Eq. 3.8).
    pub obstacles: Vec<Obstacle>,
}

/// The point reflectors of one antenna–tag pair: the snapshot's own plus each wall's specular
/// point for this pair (image method).
fn reflectors_for<'a>(
    snap: &'a RfSnapshot,
    antenna: &Antenna,
    tag: &Tag,
) -> std::borrow::Cow<'a, [Reflector]> {
    if snap.walls.is_empty() {
        return std::borrow::Cow::Borrowed(&snap.reflectors);
    }
    let mut all = snap.reflectors.clone();
    all.extend(snap.walls.iter().filter_map(|w| {
        channel::specular_point(&antenna.position, &tag.position, w).map(|position| Reflector {
            position,
            mu: w.mu,
            phi: w.phi,
        })
    }));
    std::borrow::Cow::Owned(all)
}

/// Where everything is at time `t_s` (seconds since the session start).
pub trait RfWorld: Send {
    /// The RF world at `t_s`.
    fn rf_at(&self, t_s: f64) -> RfSnapshot;
    /// How many tags there are (constant over the session).
    fn tag_count(&self) -> usize;
}

/// Reader-side settings of the simulation.
#[derive(Debug, Clone)]
pub struct SimReader {
    /// Transmit power at the port, dBm.
    pub tx_power_dbm: f64,
    /// Receiver sensitivity, dBm.
    pub sensitivity_dbm: f64,
    /// Where in its hop sequence the reader is at the session start, µs.
    pub hop_offset_us: u64,
    /// How the reader reports (noise, quantisation: the R420 notes by default).
    pub report_model: ReportModel,
    /// Search mode (the emulator's FieldContext does not carry it).
    pub search_mode: SearchMode,
}

impl Default for SimReader {
    fn default() -> Self {
        Self {
            tx_power_dbm: 30.0, // R420 maximum (captured power table ends at 30.00 dBm)
            sensitivity_dbm: channel::READER_MAX_SENSITIVITY_DBM,
            hop_offset_us: 0,
            report_model: ReportModel::r420_notes(),
            search_mode: SearchMode::DualTarget,
        }
    }
}

/// Snapshots are reused within this many µs (the scheduler asks many times per round; objects
/// move about 0.2 mm in 1 ms at conveyor speed, far below a wavelength).
const SNAPSHOT_REUSE_US: u64 = 1_000;

/// The simulated tag field (see the module docs).
pub struct SimField<W: RfWorld> {
    world: W,
    reader: SimReader,
    start_us: u64,
    seed: u64,
    scheduler: Option<Scheduler>,
    rng: ChaCha8Rng,
    cache: Option<(u64, RfSnapshot)>,
    /// The channel of the current hop-dwell and its phase offset for this visit
    /// ([`channel::channel_visit_phase_offset_rad`]: the R420 notes' 0.04 rad median shift
    /// between two visits of one channel).
    visit: Option<(u16, f64)>,
    /// Reads dropped because the channel model refused its inputs (counted, not fatal).
    pub model_errors: u64,
    /// Reads produced.
    pub reads: u64,
}

impl<W: RfWorld> SimField<W> {
    /// A field over `world`, for a session that starts at `start_us` on the reader clock.
    pub fn new(world: W, reader: SimReader, start_us: u64, seed: u64) -> Self {
        Self {
            world,
            reader,
            start_us,
            seed,
            scheduler: None,
            rng: ChaCha8Rng::seed_from_u64(seed ^ 0x0005_eed0_fa11),
            cache: None,
            visit: None,
            model_errors: 0,
            reads: 0,
        }
    }

    /// The world in the bucket of `rel_us`, computed once per bucket and lent out (the
    /// scheduler asks many times per bucket).
    fn snapshot<'c>(
        world: &W,
        cache: &'c mut Option<(u64, RfSnapshot)>,
        rel_us: u64,
    ) -> &'c RfSnapshot {
        let bucket = rel_us / SNAPSHOT_REUSE_US;
        if !matches!(cache, Some((b, _)) if *b == bucket) {
            *cache = None;
        }
        let (_, snap) = cache.get_or_insert_with(|| {
            (
                bucket,
                world.rf_at((bucket * SNAPSHOT_REUSE_US) as f64 / 1e6),
            )
        });
        snap
    }

    fn scheduler_for(&mut self, ctx: &FieldContext<'_>) -> Option<&mut Scheduler> {
        if self.scheduler.is_none() {
            let plan = if ctx.hop_table_khz.len() == 1 {
                HopPlan::fixed(ctx.hop_table_khz.to_vec(), 1)
            } else {
                HopPlan::hopping(ctx.hop_table_khz.to_vec(), ctx.dwell_us)
            };
            let plan = match plan {
                Ok(p) => p.with_phase_offset_us(self.reader.hop_offset_us),
                Err(e) => {
                    tracing::error!(error = %e, "simulated reader: bad hop table");
                    return None;
                }
            };
            let mut cfg = ReaderConfig::thesis_default(plan);
            cfg.mode_identifier = u16::try_from(ctx.mode_identifier).unwrap_or(1000);
            cfg.antennas = ctx.antennas.to_vec();
            cfg.session = match ctx.session {
                1 => Session::S1,
                2 => Session::S2,
                3 => Session::S3,
                _ => Session::S0,
            };
            cfg.search_mode = self.reader.search_mode;
            match Scheduler::new(cfg, self.world.tag_count(), self.seed) {
                Ok(s) => self.scheduler = Some(s),
                Err(e) => {
                    tracing::error!(error = %e, "simulated reader: bad configuration");
                    return None;
                }
            }
        }
        self.scheduler.as_mut()
    }
}

/// The link budget of one (antenna, tag) pair in `snap` at `f_hz`, if the model accepts it.
/// A tag of a two-tag array has its backscatter channel multiplied by its array's coupling
/// factor toward the antenna ([`super::array_coupling`]: the world's own NEC2 run of the pair,
/// not the thesis' Eq. 5.2), and its RSSI and readability re-derived from the coupled channel.
fn budget(
    snap: &RfSnapshot,
    reader: &SimReader,
    tag: usize,
    antenna: u16,
    f_hz: f64,
) -> Option<Result<channel::LinkBudget, channel::ChannelError>> {
    let t = snap.tags.get(tag).filter(|t| t.present)?;
    let a = snap.antennas.get(&antenna)?;
    let reflectors = reflectors_for(snap, a, &t.tag);
    let b = channel::link_budget(
        f_hz,
        reader.tx_power_dbm,
        a,
        &t.tag,
        &reflectors,
        &snap.obstacles,
        reader.sensitivity_dbm,
    );
    let neighbour_present = t
        .neighbour
        .and_then(|n| snap.tags.get(n))
        .is_some_and(|n| n.present);
    let (Some(c), true, Ok(b)) = (&t.coupling, neighbour_present, &b) else {
        return Some(b);
    };
    let mut b = *b;
    let Some(toward) = (a.position - t.tag.position).try_normalize(1e-12) else {
        return Some(Ok(b));
    };
    let to_array = c.array_to_world.inverse();
    let pol = channel::direct_path_polarisation(a, &(-toward));
    let (re, im) = (to_array * pol.map(|z| z.re), to_array * pol.map(|z| z.im));
    let pol_array = Vector3::from_fn(|i, _| num_complex::Complex64::new(re[i], im[i]));
    let factor = c
        .array
        .channel_factor(c.index, &(to_array * toward), &pol_array)
        .unwrap_or(num_complex::Complex64::new(1.0, 0.0));
    b.channel *= factor;
    b.rssi_dbm = channel::rssi_dbm_from_channel(b.channel, f_hz, reader.tx_power_dbm);
    b.reader_hears_tag = b.rssi_dbm >= reader.sensitivity_dbm;
    b.readable = b.tag_powered && b.reader_hears_tag;
    Some(Ok(b))
}

impl<W: RfWorld> TagField for SimField<W> {
    fn advance(
        &mut self,
        ctx: &FieldContext<'_>,
        from_us: u64,
        to_us: u64,
        out: &mut Vec<FieldRead>,
    ) {
        let from = from_us.saturating_sub(self.start_us);
        let to = to_us.saturating_sub(self.start_us);
        if to <= from {
            return;
        }
        let table: Vec<u32> = ctx.hop_table_khz.to_vec();
        let Some(_) = self.scheduler_for(ctx) else {
            return;
        };
        let (world, reader, cache) = (&self.world, &self.reader, &mut self.cache);
        let Some(scheduler) = self.scheduler.as_mut() else {
            return;
        };
        let readable = |tag: usize, antenna: u16, ch: u16, t_us: u64| {
            let Some(khz) = table.get(usize::from(ch).saturating_sub(1)) else {
                return false;
            };
            let snap = Self::snapshot(world, cache, t_us);
            matches!(budget(snap, reader, tag, antenna, f64::from(*khz) * 1e3), Some(Ok(b)) if b.readable)
        };
        let scheduled = match scheduler.schedule(from, to, readable) {
            Ok(s) => s,
            Err(e) => {
                tracing::error!(error = %e, "simulated reader: scheduling failed");
                return;
            }
        };
        for s in scheduled {
            let snap = Self::snapshot(&self.world, &mut self.cache, s.t_us);
            let f_hz = f64::from(s.frequency_hz);
            let Some(Ok(b)) = budget(snap, &self.reader, s.tag, s.antenna, f_hz) else {
                self.model_errors += 1;
                continue;
            };
            let (Some(t), Some(a)) = (snap.tags.get(s.tag), snap.antennas.get(&s.antenna)) else {
                self.model_errors += 1;
                continue;
            };
            let v_r = channel::radial_velocity_mps(&a.position, &t.tag.position, &t.velocity)
                .unwrap_or(0.0);
            // A new dwell (the hop scheduler moved to another channel) re-tunes the reader:
            // every read of the visit shares one phase offset (R420 notes, "revisit shift").
            let visit_offset = match self.visit {
                Some((ch, offset)) if ch == s.channel_index => offset,
                _ => {
                    let offset = channel::channel_visit_phase_offset_rad(&mut self.rng);
                    self.visit = Some((s.channel_index, offset));
                    offset
                }
            };
            let truth = channel::ReadTruth {
                phase_rad: b.channel.arg() + visit_offset,
                rssi_dbm: b.rssi_dbm,
                radial_velocity_mps: v_r,
                f_hz,
            };
            let mode = ReaderMode::from_mode_identifier(ctx.mode_identifier)
                .unwrap_or(ReaderMode::MaxThroughput);
            match channel::report_with_model(&truth, mode, &self.reader.report_model, &mut self.rng)
            {
                Ok(r) => {
                    self.reads += 1;
                    out.push(FieldRead {
                        epc: t.epc.clone(),
                        antenna: s.antenna,
                        channel_index: s.channel_index,
                        time_utc_us: self.start_us + s.t_us,
                        phase_raw: r.phase_raw,
                        rssi_centi_dbm: r.rssi_centi_dbm,
                        doppler_raw: r.doppler_raw,
                    });
                }
                Err(_) => self.model_errors += 1,
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Point3, Unit};

    /// One H47 tag 1 m in front of antenna 1, and one 30 m away (out of range).
    struct Static;

    impl RfWorld for Static {
        fn rf_at(&self, _t_s: f64) -> RfSnapshot {
            let down = Unit::new_normalize(Vector3::new(0.0, 0.0, -1.0));
            let mut antennas = BTreeMap::new();
            antennas.insert(1, Antenna::thesis(Point3::new(0.0, 0.0, 1.0), down));
            let tag = |epc: u8, z: f64| RfTag {
                epc: vec![0x30, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, epc],
                tag: Tag::h47(Point3::new(0.0, 0.0, z), Unit::new_normalize(Vector3::x())),
                velocity: Vector3::zeros(),
                present: true,
                neighbour: None,
                coupling: None,
            };
            RfSnapshot {
                antennas,
                tags: vec![tag(1, 0.0), tag(2, -29.0)],
                ..RfSnapshot::default()
            }
        }
        fn tag_count(&self) -> usize {
            2
        }
    }

    #[test]
    fn a_tag_in_range_is_read_about_every_14_ms_and_one_out_of_range_never() {
        let table: Vec<u32> = (0..16).map(|i| 920_625 + 250 * i).collect();
        let ctx = FieldContext {
            antennas: &[1],
            hop_table_khz: &table,
            dwell_us: 2_000_000,
            mode_identifier: 1000,
            session: 0,
        };
        let start = 1_765_000_000_000_000;
        let mut f = SimField::new(Static, SimReader::default(), start, 1);
        let mut out = Vec::new();
        f.advance(&ctx, start, start + 1_000_000, &mut out);
        assert!(
            out.iter().all(|r| r.epc[11] == 1),
            "the far tag is never read"
        );
        // The R420 notes: one tag alone reads at ~69.7/s.
        assert!((55..=80).contains(&out.len()), "{} reads in 1 s", out.len());
        // Phase is a multiple of 4 (notes: effective 10-bit) and RSSI realistic at 1 m.
        assert!(out.iter().all(|r| r.phase_raw % 4 == 0));
        let rssi = f64::from(out[0].rssi_centi_dbm) / 100.0;
        assert!((-60.0..-30.0).contains(&rssi), "{rssi} dBm at 1 m");
        // Same seed, same reads; split interval, same reads.
        let mut g = SimField::new(Static, SimReader::default(), start, 1);
        let mut a = Vec::new();
        g.advance(&ctx, start, start + 400_000, &mut a);
        g.advance(&ctx, start + 400_000, start + 1_000_000, &mut a);
        assert_eq!(a, out);
    }

    #[test]
    fn each_visit_of_a_channel_shifts_every_read_of_it_alike() {
        // Two channels, 100 ms dwells: 20 visits in 2 s. With the reader's noise off, a static
        // tag's phase is one value per visit, and visits of one channel differ by the notes'
        // revisit shift (median 0.04 rad between two visits).
        let table = [920_625u32, 920_875];
        let ctx = FieldContext {
            antennas: &[1],
            hop_table_khz: &table,
            dwell_us: 100_000,
            mode_identifier: 1000,
            session: 0,
        };
        let start = 1_765_000_000_000_000;
        let mut model = ReportModel::r420_notes().with_noise_scales(0.0, 0.0, 0.0, 0.0);
        model.pr_ask_pi_probability = 0.0;
        let reader = SimReader {
            report_model: model,
            ..SimReader::default()
        };
        let mut f = SimField::new(Static, reader, start, 3);
        let mut out = Vec::new();
        f.advance(&ctx, start, start + 2_000_000, &mut out);
        let mut visits: Vec<(u16, Vec<u16>)> = Vec::new();
        for r in &out {
            match visits.last_mut() {
                Some((ch, phases)) if *ch == r.channel_index => phases.push(r.phase_raw),
                _ => visits.push((r.channel_index, vec![r.phase_raw])),
            }
        }
        assert!(visits.len() >= 18, "{} visits", visits.len());
        for (_, phases) in &visits {
            assert!(
                phases.iter().all(|p| *p == phases[0]),
                "one value per visit: {phases:?}"
            );
        }
        let first: Vec<f64> = visits
            .iter()
            .filter(|(ch, _)| *ch == visits[0].0)
            .map(|(_, p)| f64::from(p[0]) * std::f64::consts::TAU / 4096.0)
            .collect();
        let mut shifts: Vec<f64> = first.windows(2).map(|w| (w[1] - w[0]).abs()).collect();
        shifts.sort_by(f64::total_cmp);
        let median = shifts[shifts.len() / 2];
        assert!(
            (0.005..0.2).contains(&median),
            "median revisit shift {median} rad: {shifts:?}"
        );
    }
}

#[cfg(test)]
mod coupling_tests {
    use super::*;
    use nalgebra::{Point3, Unit};

    /// Two single-dipole tags 4 cm apart, 1 m below antenna 1, dipoles along y, coupled
    /// through `coupling` when given (the array frame is the world's).
    fn snapshot_with(
        coupling: Option<std::sync::Arc<super::super::array_coupling::ArrayCoupling>>,
    ) -> RfSnapshot {
        let down = Unit::new_normalize(Vector3::new(0.0, 0.0, -1.0));
        let mut antennas = BTreeMap::new();
        antennas.insert(1, Antenna::thesis(Point3::new(0.0, 0.0, 1.0), down));
        let y = Unit::new_normalize(Vector3::y());
        let tag = |x: f64, n: usize, index: usize| RfTag {
            epc: vec![n as u8],
            tag: Tag::single_dipole(Point3::new(x, 0.0, 0.0), y),
            velocity: Vector3::zeros(),
            present: true,
            neighbour: coupling.is_some().then_some(n),
            coupling: coupling.clone().map(|array| TagCoupling {
                array,
                index,
                array_to_world: nalgebra::UnitQuaternion::identity(),
            }),
        };
        RfSnapshot {
            antennas,
            tags: vec![tag(-0.02, 1, 0), tag(0.02, 0, 1)],
            ..RfSnapshot::default()
        }
    }

    #[test]
    fn a_two_tag_array_changes_each_tags_channel_by_its_coupling_factor() {
        use super::super::array_coupling::{compute, world_pair};
        let nec = crate::antenna::run::Nec2c::default();
        if let Err(e) = nec.version() {
            eprintln!("skipped: {e}");
            return;
        }
        let r = SimReader::default();
        let f = 920.625e6;
        let pair = world_pair(
            &crate::antenna::geometry::MeanderDipole::e51_like(),
            0.04,
            f,
            1,
            &nec,
        )
        .unwrap();
        let c = std::sync::Arc::new(compute(&pair, &nec).unwrap());
        let alone = budget(&snapshot_with(None), &r, 0, 1, f).unwrap().unwrap();
        let snap = snapshot_with(Some(c.clone()));
        let paired = budget(&snap, &r, 0, 1, f).unwrap().unwrap();
        // Tag 1 at (−2, 0, 0) cm sees the antenna at (0, 0, 1) m: the factor toward it, for
        // the antenna's circular field travelling down.
        let a = &snap.antennas[&1];
        let toward = (a.position - snap.tags[0].tag.position).normalize();
        let pol = channel::direct_path_polarisation(a, &(-toward));
        let factor = c.channel_factor(0, &toward, &pol).unwrap();
        assert!((paired.channel - alone.channel * factor).norm() < 1e-12 * alone.channel.norm());
        let expected = alone.rssi_dbm + 20.0 * factor.norm().log10();
        assert!((paired.rssi_dbm - expected).abs() < 1e-9);
        assert!(
            (factor - 1.0).norm() > 0.05,
            "coupling has an effect: {factor}"
        );
    }

    #[test]
    fn a_wall_acts_as_a_reflector_at_its_specular_point() {
        // The wall x = 0.5 facing -x, 2 m square; antenna 1 m above tag 0 (at x = -0.02).
        let wall = PlanarReflector {
            center: Point3::new(0.5, 0.0, 0.5),
            normal: Unit::new_normalize(-Vector3::x()),
            axes: [Vector3::y_axis(), Vector3::z_axis()],
            half_size_m: [1.0, 1.0],
            mu: 0.45,
            phi: 2.1,
        };
        let r = SimReader::default();
        let f = 920.625e6;
        let bare = snapshot_with(None);
        let mut walled = snapshot_with(None);
        walled.walls.push(wall);
        // By hand: A = (0,0,1), T = (-0.02,0,0), heights above the plane 0.5 and 0.52: the
        // bounce is at z = 1 - 1·0.5/1.02 on the plane x = 0.5.
        let mut explicit = snapshot_with(None);
        explicit.reflectors.push(Reflector {
            position: Point3::new(0.5, 0.0, 1.0 - 0.5 / 1.02),
            mu: 0.45,
            phi: 2.1,
        });
        let b_bare = budget(&bare, &r, 0, 1, f).unwrap().unwrap();
        let b_wall = budget(&walled, &r, 0, 1, f).unwrap().unwrap();
        let b_explicit = budget(&explicit, &r, 0, 1, f).unwrap().unwrap();
        assert!((b_wall.rssi_dbm - b_explicit.rssi_dbm).abs() < 1e-9);
        assert!((b_wall.channel - b_explicit.channel).norm() < 1e-9 * b_wall.channel.norm());
        assert!(
            (b_wall.rssi_dbm - b_bare.rssi_dbm).abs() > 0.1
                || (b_wall.channel.arg() - b_bare.channel.arg()).abs() > 0.01,
            "the wall changes the channel"
        );
    }
}
