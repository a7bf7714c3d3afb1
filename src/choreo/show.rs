//! A show: the formation's roles. Each robot of the formation dances the
//! show's main dance, its mirror, or a dance of its own (a show has roles).
//! Saved as RON beside the dances it names (paths relative to the show).
//!
//! ```ron
//! (
//!   format: 1,
//!   dance: "demo.ron",
//!   roles: [
//!     (dance: None, mirror: false),
//!     (dance: None, mirror: true),
//!     (dance: Some("solo.ron"), mirror: false),
//!   ],
//!   places: ["nao3", "nao1", "nao2"],
//!   floor: [(0.0, -0.6), (0.0, 0.6), (-0.9, 0.0)],
//! )
//! ```

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::file::{self, FileError};
use super::model::{Choreography, Tangent, Track};
use super::nao::Joint;

/// How far from the stage's centre a place may stand, m, along either
/// axis (the 3D view frames a formation up to about twice that across).
pub const MAX_FLOOR_M: f64 = 15.0;

/// One robot's part.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Role {
    /// Its own dance (relative to the show file); None: the main dance.
    #[serde(default)]
    pub dance: Option<String>,
    /// Dance it mirrored, left ↔ right.
    #[serde(default)]
    pub mirror: bool,
}

/// The formation's roles, in formation order (robot 1 first). Robots past
/// the last role dance the main dance.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Show {
    /// Format version (1).
    pub format: u32,
    /// The main dance (relative to the show file).
    pub dance: String,
    /// The roles.
    #[serde(default)]
    pub roles: Vec<Role>,
    /// The robots' names in formation order: the robot named `places[i]`
    /// stands at place i (and dances role i) whenever it joins, so a robot
    /// that joins never moves the others. A robot not named here takes the
    /// first place after them.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub places: Vec<String>,
    /// Where each place stands on the floor, place by place from the
    /// first, as (x, y) in metres: x towards the audience, y to the
    /// robots' left. Places past the list stand on the studio's grid.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub floor: Vec<(f64, f64)>,
}

impl Show {
    /// Reads a show file.
    pub fn load(path: &Path) -> Result<Self, FileError> {
        let text = std::fs::read_to_string(path).map_err(|source| FileError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let show = crate::fsutil::parse_ron::<Show>(&text, &path.display().to_string())?;
        // A well-formed lie: a place a kilometre off, or not a number,
        // would throw the 3D view's framing away.
        if let Some((i, (x, y))) = show
            .floor
            .iter()
            .enumerate()
            .find(|(_, (x, y))| !(x.abs() <= MAX_FLOOR_M && y.abs() <= MAX_FLOOR_M))
        {
            return Err(FileError::Format(format!(
                "{}: floor[{i}]: ({x}, {y}) is off the stage (each within ±{MAX_FLOOR_M} m)",
                path.display()
            )));
        }
        Ok(show)
    }

    /// Saves it atomically.
    pub fn save(&self, path: &Path) -> Result<(), FileError> {
        let config = ron::ser::PrettyConfig::new()
            .struct_names(false)
            .indentor("  ".to_string());
        let mut text = ron::ser::to_string_pretty(self, config).map_err(|e| FileError::Format(e.to_string()))?;
        text.push('\n');
        crate::fsutil::write_atomic(path, text.as_bytes()).map_err(|source| FileError::Io {
            path: path.to_path_buf(),
            source,
        })
    }

    /// The role of robot `i` (0-based).
    pub fn role(&self, i: usize) -> Role {
        self.roles.get(i).cloned().unwrap_or_default()
    }

    /// A file the show names, resolved against the show file's folder.
    pub fn resolve(show_path: &Path, file: &str) -> PathBuf {
        show_path.parent().unwrap_or_else(|| Path::new(".")).join(file)
    }

    /// Loads every dance the roles name (the main one first), mirrored
    /// where the role says so: one per role, then the main dance for the
    /// robots past the roles.
    pub fn dances(&self, show_path: &Path) -> Result<(Choreography, Vec<Choreography>), FileError> {
        let main = file::load(&Self::resolve(show_path, &self.dance))?;
        let mut out = Vec::with_capacity(self.roles.len());
        for r in &self.roles {
            let d = match &r.dance {
                Some(f) => file::load(&Self::resolve(show_path, f))?,
                None => main.clone(),
            };
            out.push(if r.mirror { mirrored(&d) } else { d });
        }
        Ok((main, out))
    }
}

/// The dance mirrored left ↔ right: each track goes to the other side's
/// joint, rolls and yaws change sign (the head's too; the hip yaw-pitch,
/// one motor for both hips, keeps it), and so do their Bézier handles.
pub fn mirrored(d: &Choreography) -> Choreography {
    let mut out = d.clone();
    out.name = format!("{} (mirrored)", d.name);
    out.tracks = d
        .tracks
        .iter()
        .map(|t| match Joint::from_name(&t.joint) {
            Some(j) => {
                let (other, sign) = j.mirror();
                let flip = |tg: Tangent| match tg {
                    Tangent::Bezier(dt, dv) => Tangent::Bezier(dt, dv * sign),
                    x => x,
                };
                Track {
                    joint: other.name().to_string(),
                    mute: t.mute,
                    keys: t
                        .keys
                        .iter()
                        .map(|k| super::model::Key {
                            t: k.t,
                            v: (k.v * sign).clamp(other.spec().min, other.spec().max),
                            left: flip(k.left),
                            right: flip(k.right),
                        })
                        .collect(),
                }
            }
            None => t.clone(),
        })
        .collect();
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::choreo::{demo::demo_dance, Sampler};

    #[test]
    fn a_mirrored_dance_is_the_other_side_and_twice_mirrored_is_itself() {
        let d = demo_dance();
        let m = mirrored(&d);
        let (a, b) = (Sampler::new(&d), Sampler::new(&m));
        for t in [0.3, 5.1, 17.8] {
            let (pa, pb) = (a.pose(t), b.pose(t));
            let l = pa[Joint::LShoulderRoll.index()];
            let r = pb[Joint::RShoulderRoll.index()];
            assert!(
                (l + r).abs() < 1e-9 || !l.is_finite(),
                "roll mirrors with a sign at {t}"
            );
            let lp = pa[Joint::LShoulderPitch.index()];
            let rp = pb[Joint::RShoulderPitch.index()];
            assert!((lp - rp).abs() < 1e-9 || !lp.is_finite(), "pitch mirrors as is");
        }
        let back = mirrored(&m);
        assert_eq!(back.tracks.len(), d.tracks.len());
        for t in &d.tracks {
            let u = back.tracks.iter().find(|u| u.joint == t.joint).expect("same joints");
            assert_eq!(u.keys, t.keys, "{}", t.joint);
        }
    }

    #[test]
    fn a_show_saves_and_loads_its_roles_and_their_dances() {
        let dir = std::env::temp_dir().join(format!("chorus-show-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        crate::choreo::save(&demo_dance(), &dir.join("main.ron")).expect("main");
        let show = Show {
            format: 1,
            dance: "main.ron".into(),
            roles: vec![
                Role::default(),
                Role {
                    dance: None,
                    mirror: true,
                },
            ],
            places: vec!["nao3".into(), "nao1".into()],
            floor: vec![(0.5, -0.25), (0.0, 1.0)],
        };
        let path = dir.join("show.ron");
        show.save(&path).expect("save");
        let back = Show::load(&path).expect("load");
        assert_eq!(back.floor, show.floor);
        // A place off the stage is refused, with where it is.
        let far = Show {
            floor: vec![(0.0, 0.0), (20.0, 0.0)],
            ..show.clone()
        };
        let far_path = dir.join("far.ron");
        far.save(&far_path).expect("save");
        let e = Show::load(&far_path).expect_err("off the stage").to_string();
        assert!(e.contains("floor[1]") && e.contains("20"), "{e}");
        assert_eq!(back, show);
        let (main, roles) = back.dances(&path).expect("dances");
        assert_eq!(roles.len(), 2);
        assert_eq!(roles[0], main);
        assert_eq!(roles[1], mirrored(&main));
        assert_eq!(back.role(5), Role::default(), "past the roles: the main dance");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
