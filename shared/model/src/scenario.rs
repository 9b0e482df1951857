//! Scenario files: the terrain a trial runs on and its goal. Only the
//! simulator and the judges read them; the controller never does.

use crate::config::{self, ConfigError, Invalid};
use crate::rng::SplitMix64;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Built-in scenarios, shipped as files and compiled in.
pub const BUILT_INS: [(&str, &str); 6] = [
    ("flat", include_str!("../../data/scenarios/flat.toml")),
    ("incline", include_str!("../../data/scenarios/incline.toml")),
    ("stairs", include_str!("../../data/scenarios/stairs.toml")),
    ("blocks", include_str!("../../data/scenarios/blocks.toml")),
    ("rough", include_str!("../../data/scenarios/rough.toml")),
    ("turn", include_str!("../../data/scenarios/turn.toml")),
];

/// Friction coefficient of terrain that does not state its own: hard
/// plastic (the PhantomX foot tips, ABS/nylon) on wood or plywood, whose
/// static coefficient tables give as about 0.4-0.6 (The Engineering
/// Toolbox, "Friction and Friction Coefficients"; published plastic-on-wood
/// figures). The paper's wooden incline is "a bit slippery" for its robot,
/// so the middle of that range rather than the 0.8 used before.
pub const DEFAULT_FRICTION: f64 = 0.5;

fn default_friction() -> f64 {
    DEFAULT_FRICTION
}

/// Most vertices a height field may have (keeps a typo from eating memory).
const MAX_HEIGHTFIELD_VERTICES: usize = 1_000_000;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    pub name: String,
    /// The trial succeeds when the body centre crosses x = goal_x_m.
    pub goal_x_m: f64,
    /// A course that turns towards +y ends at the line y = goal_y_m
    /// instead (goal_x_m is then the x the course ends on).
    #[serde(default)]
    pub goal_y_m: Option<f64>,
    /// Simulated seconds.
    pub time_limit_s: f64,
    /// Friction coefficient of all terrain unless a box sets its own;
    /// optional, [`DEFAULT_FRICTION`] when left out.
    #[serde(default = "default_friction")]
    pub friction: f64,
    #[serde(default)]
    pub start: Start,
    #[serde(default, rename = "box")]
    pub boxes: Vec<TerrainBox>,
    pub heightfield: Option<HeightfieldSpec>,
    /// Points the body centre must pass, in order, within the judge's
    /// tolerance. Only the trial's operator and judge read them.
    #[serde(default, rename = "waypoint")]
    pub waypoints: Vec<Waypoint>,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Waypoint {
    pub x_m: f64,
    pub y_m: f64,
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Start {
    pub x_m: f64,
    pub y_m: f64,
    pub yaw_deg: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TerrainBox {
    pub center_m: [f64; 3],
    pub size_m: [f64; 3],
    /// Roll, pitch, yaw about the fixed x, y, z axes: R = Rz(yaw) Ry(pitch) Rx(roll).
    #[serde(default)]
    pub rpy_deg: [f64; 3],
    pub friction: Option<f64>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HeightfieldSpec {
    /// x, y of its corner with the smallest coordinates.
    pub origin_m: [f64; 2],
    pub size_m: [f64; 2],
    pub cell_m: f64,
    /// Heights are drawn uniformly within +-amplitude around a mean of
    /// +amplitude, so the patch rests on the ground plane; its rim is at 0.
    pub amplitude_m: f64,
    pub seed: u64,
    pub friction: Option<f64>,
}

impl Scenario {
    /// A built-in name or a path to a scenario file.
    pub fn resolve(name_or_path: &str) -> Result<Scenario, ConfigError> {
        if let Some((name, text)) = BUILT_INS.iter().find(|(name, _)| *name == name_or_path) {
            return Scenario::parse(&format!("built-in scenario {name}"), text);
        }
        let path = Path::new(name_or_path);
        if !path.exists() {
            let names: Vec<_> = BUILT_INS.iter().map(|(n, _)| *n).collect();
            return Err(ConfigError::new(
                name_or_path,
                None,
                format!(
                    "no such file, and not a built-in scenario ({})",
                    names.join(", ")
                ),
            ));
        }
        Scenario::load(path)
    }

    pub fn load(path: &Path) -> Result<Scenario, ConfigError> {
        let text = config::read_file(path)?;
        Scenario::parse(&path.display().to_string(), &text)
    }

    pub fn parse(source: &str, text: &str) -> Result<Scenario, ConfigError> {
        let scenario: Scenario = config::parse_toml(source, text)?;
        scenario
            .validate()
            .map_err(|e| e.into_config_error(source))?;
        Ok(scenario)
    }

    pub fn validate(&self) -> Result<(), Invalid> {
        config::finite("goal_x_m", self.goal_x_m)?;
        if let Some(y) = self.goal_y_m {
            config::finite("goal_y_m", y)?;
        }
        for (i, w) in self.waypoints.iter().enumerate() {
            config::finite(&format!("waypoint[{i}].x_m"), w.x_m)?;
            config::finite(&format!("waypoint[{i}].y_m"), w.y_m)?;
        }
        config::positive("time_limit_s", self.time_limit_s)?;
        config::non_negative("friction", self.friction)?;
        config::finite("start.x_m", self.start.x_m)?;
        config::finite("start.y_m", self.start.y_m)?;
        config::finite("start.yaw_deg", self.start.yaw_deg)?;
        for (i, b) in self.boxes.iter().enumerate() {
            config::all_finite(&format!("box[{i}].center_m"), &b.center_m)?;
            config::all_positive(&format!("box[{i}].size_m"), &b.size_m)?;
            config::all_finite(&format!("box[{i}].rpy_deg"), &b.rpy_deg)?;
            if let Some(f) = b.friction {
                config::non_negative(&format!("box[{i}].friction"), f)?;
            }
        }
        if let Some(h) = &self.heightfield {
            config::all_finite("heightfield.origin_m", &h.origin_m)?;
            config::all_positive("heightfield.size_m", &h.size_m)?;
            config::positive("heightfield.cell_m", h.cell_m)?;
            config::non_negative("heightfield.amplitude_m", h.amplitude_m)?;
            if let Some(f) = h.friction {
                config::non_negative("heightfield.friction", f)?;
            }
            let (nx, ny) = h.vertex_counts();
            if nx < 2 || ny < 2 {
                return Err(Invalid::new(
                    "heightfield.cell_m",
                    "must be at most the height field's size",
                ));
            }
            if nx * ny > MAX_HEIGHTFIELD_VERTICES {
                return Err(Invalid::new(
                    "heightfield.cell_m",
                    format!(
                        "gives {} vertices, more than {MAX_HEIGHTFIELD_VERTICES}",
                        nx * ny
                    ),
                ));
            }
        }
        Ok(())
    }
}

impl HeightfieldSpec {
    /// Vertices along x and along y.
    pub fn vertex_counts(&self) -> (usize, usize) {
        let count = |size: f64| (size / self.cell_m).round() as usize + 1;
        (count(self.size_m[0]), count(self.size_m[1]))
    }

    /// Vertex spacing along x and y (the cell adjusted to fit the size exactly).
    pub fn spacing_m(&self) -> (f64, f64) {
        let (nx, ny) = self.vertex_counts();
        (
            self.size_m[0] / (nx - 1) as f64,
            self.size_m[1] / (ny - 1) as f64,
        )
    }

    /// Heights above z = 0, `heights[iy][ix]` at
    /// (origin_x + ix * dx, origin_y + iy * dy). Deterministic in the seed.
    pub fn heights(&self) -> Vec<Vec<f64>> {
        let (nx, ny) = self.vertex_counts();
        let mut rng = SplitMix64::new(self.seed);
        (0..ny)
            .map(|iy| {
                (0..nx)
                    .map(|ix| {
                        let noise = 2.0 * rng.next_f64() - 1.0;
                        let rim = ix == 0 || iy == 0 || ix == nx - 1 || iy == ny - 1;
                        if rim {
                            0.0
                        } else {
                            self.amplitude_m * (1.0 + noise)
                        }
                    })
                    .collect()
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MINIMAL: &str = "name = \"t\"\ngoal_x_m = 1.0\ntime_limit_s = 10\nfriction = 0.8\n";

    #[test]
    fn every_built_in_parses() {
        for (name, _) in BUILT_INS {
            let scenario = Scenario::resolve(name).unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(scenario.name, name);
        }
    }

    #[test]
    fn the_issue_example_parses() {
        let text = r#"
name = "my-course"
goal_x_m = 1.2
time_limit_s = 400
friction = 0.8
[start]
x_m = 0.0
y_m = 0.0
yaw_deg = 0.0
[[box]]
center_m = [0.5, 0.0, 0.02]
size_m = [0.3, 1.0, 0.04]
rpy_deg = [0.0, -20.0, 0.0]
friction = 0.6
[heightfield]
origin_m = [0.3, -0.5]
size_m = [1.0, 1.0]
cell_m = 0.05
amplitude_m = 0.015
seed = 7
"#;
        let s = Scenario::parse("example.toml", text).unwrap();
        assert_eq!(s.boxes.len(), 1);
        assert_eq!(s.boxes[0].rpy_deg, [0.0, -20.0, 0.0]);
        let h = s.heightfield.unwrap();
        assert_eq!(h.vertex_counts(), (21, 21));
        let heights = h.heights();
        assert_eq!(heights, h.heights(), "deterministic");
        let inner: Vec<f64> = heights[1..20]
            .iter()
            .flat_map(|r| r[1..20].to_vec())
            .collect();
        assert!(inner.iter().all(|&z| (0.0..=0.03).contains(&z)));
        let mean = inner.iter().sum::<f64>() / inner.len() as f64;
        assert!((mean - 0.015).abs() < 0.002, "{mean}");
        assert!(heights[0].iter().all(|&z| z == 0.0));
    }

    #[test]
    fn a_missing_friction_is_the_cited_default() {
        let s = Scenario::parse(
            "m.toml",
            "name = \"t\"\ngoal_x_m = 1.0\ntime_limit_s = 10\n",
        )
        .unwrap();
        assert_eq!(s.friction, 0.5);
        assert_eq!(s.friction, DEFAULT_FRICTION);
        for (name, _) in BUILT_INS {
            let built_in = Scenario::resolve(name).unwrap();
            assert_eq!(built_in.friction, DEFAULT_FRICTION, "{name}");
        }
    }

    #[test]
    fn a_missing_start_is_the_origin() {
        let s = Scenario::parse("m.toml", MINIMAL).unwrap();
        assert_eq!(s.start, Start::default());
        assert!(s.boxes.is_empty() && s.heightfield.is_none());
    }

    fn error_of(text: &str) -> ConfigError {
        Scenario::parse("bad.toml", text).unwrap_err()
    }

    #[test]
    fn unknown_key_is_refused_naming_file_and_key() {
        let e = error_of(&format!("{MINIMAL}gaol_x_m = 2\n"));
        assert_eq!(e.key.as_deref(), Some("gaol_x_m"));
        assert!(e.to_string().starts_with("bad.toml: key `gaol_x_m`"), "{e}");
        let e = error_of(&format!(
            "{MINIMAL}[[box]]\ncenter_m = [0,0,0]\nsize_m = [1,1,1]\ncolour = 3\n"
        ));
        assert_eq!(e.key.as_deref(), Some("colour"), "{e}");
    }

    #[test]
    fn missing_field_is_refused() {
        let e = error_of("name = \"t\"\ntime_limit_s = 10\nfriction = 0.8\n");
        assert_eq!(e.key.as_deref(), Some("goal_x_m"), "{e}");
        assert!(e.to_string().contains("missing field"), "{e}");
    }

    #[test]
    fn negative_size_and_nan_are_refused() {
        let e = error_of(&format!(
            "{MINIMAL}[[box]]\ncenter_m = [0,0,0]\nsize_m = [1,-1,1]\n"
        ));
        assert_eq!(e.key.as_deref(), Some("box[0].size_m[1]"), "{e}");
        assert!(e.to_string().contains("-1"), "{e}");
        let e = error_of("name = \"t\"\ngoal_x_m = nan\ntime_limit_s = 10\nfriction = 0.8\n");
        assert_eq!(e.key.as_deref(), Some("goal_x_m"), "{e}");
        let e = error_of(&format!(
            "{MINIMAL}[heightfield]\norigin_m = [0, 0]\nsize_m = [1, 1]\ncell_m = 0.05\namplitude_m = -0.01\nseed = 1\n"
        ));
        assert_eq!(e.key.as_deref(), Some("heightfield.amplitude_m"), "{e}");
    }

    #[test]
    fn unknown_name_lists_the_built_ins() {
        let e = Scenario::resolve("no-such-course").unwrap_err();
        assert!(
            e.to_string()
                .contains("flat, incline, stairs, blocks, rough"),
            "{e}"
        );
    }
}
