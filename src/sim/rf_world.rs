//! The scene as the RF side sees it: [`SceneRf`] turns a [`Scene`]'s state at time t into the
//! antennas, tags, reflectors and obstacles of the channel model ([`super::channel`]).

use std::collections::BTreeMap;
use std::sync::Arc;

use nalgebra::{Isometry3, Point3, Translation3, Unit, UnitQuaternion, Vector3};

use super::array_coupling::{self, ArrayCoupling};
use super::channel::{self, Antenna, AntennaPort, Obstacle, PlanarReflector, Reflector, Tag};
use super::clutter;
use super::field::{RfSnapshot, RfTag, RfWorld, TagCoupling};
use super::scene::{Scene, TagKind};

/// A scene, queried by the simulated reader.
#[derive(Debug, Clone)]
pub struct SceneRf {
    scene: Scene,
    epcs: Vec<Vec<u8>>,
    /// The walls that reflect (`mu` given); static, so computed once.
    walls: Vec<PlanarReflector>,
    /// Each antenna's cos^q pattern for its gain (a bisection: found once, not per query).
    patterns: Vec<Option<channel::AntennaPattern>>,
    /// The scene's point reflectors followed by its room clutter ([`clutter`]); static, so
    /// drawn once.
    reflectors: Vec<Reflector>,
    /// Each two-tag array's coupling (scene order of arrays), from the world's own NEC2 run
    /// ([`super::array_coupling`]); `None` for an array read apart.
    couplings: Vec<Option<Arc<ArrayCoupling>>>,
}

/// Why a scene's RF side could not be built.
#[derive(Debug, thiserror::Error)]
pub enum SceneRfError {
    /// An array's coupling could not be computed.
    #[error("two-tag array of object {object}: coupling from NEC2: {source}")]
    Coupling {
        /// The object carrying it.
        object: u32,
        /// Why.
        source: crate::antenna::pattern::PatternError,
    },
    /// An array of tags the coupling has no wire model for.
    #[error("two-tag array of object {object}: kind {kind:?}: the simulator models the coupling of single-dipole tags only")]
    Kind {
        /// The object carrying it.
        object: u32,
        /// Its tag kind.
        kind: TagKind,
    },
}

/// The frequency an array's coupling is computed at: the fixed one, or the middle of the
/// region's band (China 920.625–924.375 MHz, FCC 902.75–927.25 MHz; R420 notes). Across a band
/// the coupling changes by ~kD·Δf/f, 0.02 rad at 4 cm over 26 MHz.
fn coupling_frequency_hz(scene: &Scene) -> f64 {
    match scene.reader.region {
        super::scene::Region::Fixed => scene.reader.fixed_frequency_hz.unwrap_or(922.5e6),
        super::scene::Region::China => 922.5e6,
        super::scene::Region::Fcc => 915.0e6,
    }
}

/// Interval at which antenna and tag positions are sampled for the clutter's keep-out, s.
const KEEP_OUT_SAMPLE_S: f64 = 0.25;

/// Where the scene's antennas and tags are over the whole session (every
/// [`KEEP_OUT_SAMPLE_S`]), for the clutter's keep-out.
fn occupied_points(scene: &Scene) -> Vec<Point3<f64>> {
    let steps = (scene.duration_s.max(0.0) / KEEP_OUT_SAMPLE_S)
        .ceil()
        .min(1e5) as u32;
    let mut points = Vec::new();
    for i in 0..=steps {
        let state = scene.state_at(f64::from(i) * KEEP_OUT_SAMPLE_S);
        points.extend(state.antennas.iter().map(|a| a.position_m));
        points.extend(state.tags.iter().map(|t| t.position_m));
    }
    points
}

/// Parses an EPC written as hex (validated by the scene; a bad one becomes empty and the tag
/// is never reported, which the scene validation prevents).
fn epc_bytes(hex: &str) -> Vec<u8> {
    llrp::Epc::from_hex(hex)
        .map(|e| e.as_bytes().to_vec())
        .unwrap_or_default()
}

fn unit(v: Vector3<f64>, fallback: Vector3<f64>) -> Unit<Vector3<f64>> {
    Unit::try_new(v, 1e-12).unwrap_or_else(|| Unit::new_normalize(fallback))
}

impl SceneRf {
    /// The RF view of `scene`; each coupled two-tag array's coupling computed with `nec`
    /// (its manufacturing spread drawn from the scene's seed and the array's place).
    ///
    /// # Errors
    /// An array's coupling cannot be computed (NEC2 missing or failing, a tag kind without a
    /// wire model).
    pub fn new(scene: Scene, nec: &crate::antenna::run::Nec2c) -> Result<Self, SceneRfError> {
        let epcs = scene
            .state_at(0.0)
            .tags
            .iter()
            .map(|t| epc_bytes(&t.epc))
            .collect();
        let walls = scene
            .world
            .walls
            .iter()
            .filter_map(planar_reflector)
            .collect();
        let patterns = scene
            .reader
            .antennas
            .iter()
            .map(|spec| channel::AntennaPattern::cos_q_for_gain(spec.gain_dbi, -20.0).ok())
            .collect();
        let mut reflectors: Vec<Reflector> = scene
            .reflectors
            .iter()
            .map(|r| Reflector {
                position: Point3::from(r.position_m),
                mu: r.mu,
                phi: r.phi_rad,
            })
            .collect();
        if let Some(c) = &scene.clutter {
            reflectors.extend(clutter::room_scatterers(
                c,
                scene.seed,
                &occupied_points(&scene),
            ));
        }
        let mut couplings = Vec::new();
        for (i, arr) in scene.state_at(0.0).arrays.iter().enumerate() {
            if !arr.coupled {
                couplings.push(None);
                continue;
            }
            let kind = scene
                .objects
                .iter()
                .find(|o| o.id == arr.object_id)
                .and_then(|o| o.array.as_ref())
                .map(|a| (a.kind, a.spacing_m));
            let (kind, spacing) = kind.unwrap_or((TagKind::SingleDipole, 0.04));
            if kind != TagKind::SingleDipole {
                return Err(SceneRfError::Kind {
                    object: arr.object_id,
                    kind,
                });
            }
            let err = |source| SceneRfError::Coupling {
                object: arr.object_id,
                source,
            };
            let seed = scene.seed ^ (0x5EED_0A77_0000_0000 + i as u64);
            let pair = array_coupling::world_pair(
                &crate::antenna::geometry::MeanderDipole::e51_like(),
                spacing,
                coupling_frequency_hz(&scene),
                seed,
                nec,
            )
            .map_err(err)?;
            couplings.push(Some(Arc::new(
                array_coupling::compute(&pair, nec).map_err(err)?,
            )));
        }
        Ok(Self {
            scene,
            epcs,
            walls,
            patterns,
            reflectors,
            couplings,
        })
    }
}

/// A wall as an RF reflector, when the scene gives it `mu` (and `phi_rad`, default 0).
fn planar_reflector(w: &super::scene::Wall) -> Option<PlanarReflector> {
    let mu = w.mu?;
    let normal = Unit::try_new(Vector3::from(w.normal), 1e-12)?;
    let up = Vector3::from(w.up);
    let y = Unit::try_new(up - normal.into_inner() * up.dot(&normal), 1e-12)?;
    let x = Unit::new_normalize(y.cross(&normal));
    Some(PlanarReflector {
        center: Point3::from(w.center_m),
        normal,
        axes: [x, y],
        half_size_m: [w.size_m[0] / 2.0, w.size_m[1] / 2.0],
        mu,
        phi: w.phi_rad.unwrap_or(0.0),
    })
}

impl RfWorld for SceneRf {
    fn rf_at(&self, t_s: f64) -> RfSnapshot {
        let state = self.scene.state_at(t_s);
        let mut antennas = BTreeMap::new();
        for ((a, spec), pattern) in state
            .antennas
            .iter()
            .zip(&self.scene.reader.antennas)
            .zip(&self.patterns)
        {
            let mut ant = Antenna::thesis(a.position_m, unit(a.boresight, -Vector3::z()));
            if let Some(p) = pattern {
                ant.pattern = *p;
            }
            ant.gain_dbi = spec.gain_dbi;
            ant.port = AntennaPort {
                delay_s: spec.tau_ns * 1e-9,
                phase_offset_rad: spec.c_rad,
                ..AntennaPort::default()
            };
            antennas.insert(a.port, ant);
        }
        let mut tags = state
            .tags
            .iter()
            .zip(&self.epcs)
            .map(|(t, epc)| {
                let axis = unit(t.dipole_axis, Vector3::x());
                let tag = match t.kind {
                    TagKind::H47 => Tag::h47(t.position_m, axis),
                    TagKind::SingleDipole => Tag::single_dipole(t.position_m, axis),
                };
                RfTag {
                    epc: epc.clone(),
                    tag,
                    velocity: t.velocity_mps,
                    present: t.present,
                    neighbour: None,
                    coupling: None,
                }
            })
            .collect::<Vec<_>>();
        // Two-tag arrays: each tag couples with the other (its array's NEC2 coupling), unless the scene
        // reads them apart (a non-coupling calibration recording, Sec. 5.5).
        for (arr, coupling) in state.arrays.iter().zip(&self.couplings) {
            let Some(coupling) = coupling.as_ref().filter(|_| arr.coupled) else {
                continue;
            };
            let find = |epc: &str| {
                state
                    .tags
                    .iter()
                    .position(|t| t.epc.eq_ignore_ascii_case(epc))
            };
            if let (Some(i), Some(j)) = (find(&arr.epcs[0]), find(&arr.epcs[1])) {
                for (me, other, index) in [(i, j, 0), (j, i, 1)] {
                    if let Some(t) = tags.get_mut(me) {
                        t.neighbour = Some(other);
                        t.coupling = Some(TagCoupling {
                            array: Arc::clone(coupling),
                            index,
                            array_to_world: arr.pose.rotation,
                        });
                    }
                }
            }
        }
        let reflectors = self.reflectors.clone();
        let obstacles = self
            .scene
            .obstacles
            .iter()
            .map(|o| Obstacle {
                pose: Isometry3::from_parts(
                    Translation3::from(Vector3::from(o.center_m)),
                    UnitQuaternion::from_axis_angle(&Vector3::z_axis(), o.yaw_deg.to_radians()),
                ),
                size: Vector3::from(o.size_m),
                mu: o.mu,
                phi: o.phi_rad,
            })
            .collect();
        RfSnapshot {
            antennas,
            tags,
            reflectors,
            walls: self.walls.clone(),
            obstacles,
        }
    }

    fn tag_count(&self) -> usize {
        self.epcs.len()
    }
}
