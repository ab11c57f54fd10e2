//! The robot's configuration file (TOML): the robot's body, firmware settings (wheels,
//! calibration, gains, watchdogs), the runtime's (SLAM, navigation, control) and the
//! simulator's. Every section and field is optional; missing ones take the MBot Classic
//! defaults. Gains changed through
//! the API are written back into the user's file: only the values that changed, in place, so
//! that its comments and layout stay as the user wrote them.

use crate::files::{read_text, write_atomically, FileError};
use crate::runtime::{InvalidSetting, RuntimeConfig};
use mbot_firmware::bounds::OutOfRange;
use mbot_firmware::odometry::Kinematics;
use mbot_firmware::FirmwareConfig;
use robot_core::camera::CameraMount;
use robot_core::perception::pipeline::PerceptionConfig;
use robot_core::robot::{LidarMount, RobotGeometry};
use robot_core::sim::camera_view::CameraViewConfig;
use robot_core::sim::SimConfig;
use serde::{Deserialize, Serialize};
use std::io;
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::{Mutex, PoisonError};
use toml_edit::{ArrayOfTables, DocumentMut, InlineTable, Item, Table, TableLike};

/// The whole file.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(from = "FileConfig")]
pub struct RobotConfig {
    /// The robot's size and its lidar; with the firmware's wheels and the camera's mount, its
    /// [`geometry`](Self::geometry).
    pub robot: BodySettings,
    /// The Pico's settings.
    pub firmware: FirmwareConfig,
    /// The Pi's autonomy.
    pub runtime: RuntimeConfig,
    /// The simulated robot.
    pub sim: SimConfig,
    /// The camera's mount and the simulated camera's look.
    pub camera: CameraSettings,
    /// Tags, cones and landmarks.
    pub perception: PerceptionConfig,
}

/// The file as it is written: a [`RobotConfig`] whose runtime has not yet been told of the
/// robot.
#[derive(Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
struct FileConfig {
    robot: BodySettings,
    firmware: FirmwareConfig,
    runtime: RuntimeConfig,
    sim: SimConfig,
    camera: CameraSettings,
    perception: PerceptionConfig,
}

impl From<FileConfig> for RobotConfig {
    /// Whatever reads a file tells the runtime of the file's robot.
    fn from(file: FileConfig) -> Self {
        let mut config = RobotConfig {
            robot: file.robot,
            firmware: file.firmware,
            runtime: file.runtime,
            sim: file.sim,
            camera: file.camera,
            perception: file.perception,
        };
        config.runtime.set_robot(&config.geometry());
        config
    }
}

/// The `[robot]` table: what of the robot's geometry the rest of the file does not say. The
/// wheels are the firmware's (`firmware.kinematics`) and the camera's mount is `camera.mount`,
/// so each is said once.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BodySettings {
    /// The disc about the centre of rotation that holds the whole robot, m.
    pub radius_m: f64,
    /// The outline, `[x forward, y left]` corners in order, m; empty for the disc itself.
    pub footprint_m: Vec<[f64; 2]>,
    /// Where the lidar sits.
    pub lidar: LidarMount,
}

impl Default for BodySettings {
    fn default() -> Self {
        let mbot = RobotGeometry::default();
        BodySettings {
            radius_m: mbot.radius_m,
            footprint_m: mbot.footprint_m,
            lidar: mbot.lidar,
        }
    }
}

impl BodySettings {
    /// The geometry of this body on `wheels`, with the camera at `camera`.
    fn geometry(&self, wheels: &Kinematics, camera: CameraMount) -> RobotGeometry {
        RobotGeometry {
            radius_m: self.radius_m,
            footprint_m: self.footprint_m.clone(),
            wheel_base_m: 2.0 * f64::from(wheels.base_radius_m),
            wheel_radius_m: f64::from(wheels.wheel_radius_m),
            lidar: self.lidar,
            camera,
        }
    }

    /// Its fields as the robot's geometry checks them.
    pub fn validate(&self) -> Result<(), OutOfRange> {
        self.geometry(&Kinematics::default(), CameraMount::default())
            .validate()
    }
}

/// The camera on the robot. Its intrinsics are in a camera file of their own
/// (`serve --camera-file`), written by `botlab camera-calibrate`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CameraSettings {
    /// Where the camera sits on the robot and how far it looks down.
    pub mount: CameraMount,
    /// What the simulated camera's frames look like: rate, noise, blur, exposure.
    pub sim: CameraViewConfig,
}

/// Fields an older botlab read that this one reads elsewhere, and where.
const MOVED: [(&str, &str); 3] = [
    (
        "runtime.navigation.planner.robot_radius_m",
        "the robot's radius is `robot.radius_m`, and what the planner keeps from walls beyond \
         it is `runtime.navigation.planner.margin_m` (0.18 m was `radius_m = 0.1` with \
         `margin_m = 0.08`)",
    ),
    (
        "runtime.exploration.frontiers.robot_radius_m",
        "exploration reaches what navigation reaches, with `robot.radius_m` and \
         `runtime.navigation.planner.margin_m`",
    ),
    (
        "sim.robot_radius_m",
        "the simulated robot is as big as `robot.radius_m`",
    ),
];

/// A field that has moved, where the file gives it.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("`{field}` has moved: {hint}")]
pub struct MovedField {
    /// Its old path.
    pub field: &'static str,
    /// What to write instead.
    pub hint: &'static str,
    /// Where its key is in the text.
    span: Option<Range<usize>>,
}

/// The first field of [`MOVED`] that `text` gives. A text that is not TOML has none: the
/// parser says what is wrong with it.
fn moved_field(text: &str) -> Result<(), MovedField> {
    let Ok(document) = toml_edit::Document::parse(text) else {
        return Ok(());
    };
    'fields: for (field, hint) in MOVED {
        let (mut item, mut span) = (document.as_item(), None);
        for key in field.split('.') {
            let Some((k, inner)) = item.as_table_like().and_then(|t| t.get_key_value(key)) else {
                continue 'fields;
            };
            (item, span) = (inner, k.span());
        }
        return Err(MovedField { field, hint, span });
    }
    Ok(())
}

/// A configuration file that cannot be read, or a configuration that cannot be saved.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read or written.
    #[error(transparent)]
    File(#[from] FileError),
    /// The file is there but blank: what an interrupted save by an older botlab left. Taking
    /// it for the defaults would silently lose the user's settings.
    #[error(
        "{}, line 1: the configuration file is empty; restore it, or delete it to start from the defaults",
        .path.display()
    )]
    Empty {
        /// The file.
        path: PathBuf,
    },
    /// The file is not a valid configuration.
    #[error("{}: invalid configuration: {message}", place(.path, *.at))]
    Invalid {
        /// The file.
        path: PathBuf,
        /// Line and column (from 1) of the fault, when it has one.
        at: Option<(usize, usize)>,
        /// What is wrong.
        message: String,
    },
    /// The configuration could not be turned into TOML.
    #[error("cannot encode the configuration: {0}")]
    Encode(String),
    /// The edited file would not read back as the configuration being saved; it was left as
    /// it was.
    #[error("{}: not saved: {reason}", .path.display())]
    NotSaved {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
}

/// `PATH, line L, column C`, or the path alone.
fn place(path: &Path, at: Option<(usize, usize)>) -> String {
    match at {
        Some((line, column)) => format!("{}, line {line}, column {column}", path.display()),
        None => path.display().to_string(),
    }
}

/// The line and column (from 1) of the start of `span` in `text`.
fn line_and_column(text: &str, span: Range<usize>) -> (usize, usize) {
    let offset = span.start.min(text.len());
    let before = &text.as_bytes()[..offset];
    let line_start = before
        .iter()
        .rposition(|&b| b == b'\n')
        .map_or(0, |i| i + 1);
    let column = text
        .get(line_start..offset)
        .map_or(0, |s| s.chars().count());
    (
        before.iter().filter(|&&b| b == b'\n').count() + 1,
        column + 1,
    )
}

/// A parse failure of `path`'s `text`, placed at its line when the parser says where.
fn invalid(path: &Path, text: &str, span: Option<Range<usize>>, message: &str) -> ConfigError {
    ConfigError::Invalid {
        path: path.to_path_buf(),
        at: span.map(|span| line_and_column(text, span)),
        message: message.trim().to_string(),
    }
}

/// One save at a time in this process: each reads the user's file, edits it and replaces it,
/// and two interleaved would lose one's changes.
static SAVES: Mutex<()> = Mutex::new(());

impl RobotConfig {
    /// Reads `path`; a file that does not exist yet gives the defaults (it is created on the
    /// first save). A blank file is refused, not taken for the defaults.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        if !path.exists() {
            return Ok(Self::default());
        }
        let text = read_text(path)?;
        if text.trim().is_empty() {
            return Err(ConfigError::Empty {
                path: path.to_path_buf(),
            });
        }
        Self::parse(&text).map_err(|e| {
            if let Some(e) = e.downcast_ref::<toml::de::Error>() {
                invalid(path, &text, e.span(), e.message())
            } else if let Some(moved) = e.downcast_ref::<MovedField>() {
                invalid(path, &text, moved.span.clone(), &moved.to_string())
            } else {
                invalid(path, &text, None, &format!("{e:#}"))
            }
        })
    }

    /// Parses and checks a configuration file's text.
    pub fn parse(text: &str) -> anyhow::Result<Self> {
        moved_field(text)?;
        let config: RobotConfig = toml::from_str(text)?;
        config.validate()?;
        Ok(config)
    }

    /// The robot's geometry: `[robot]` on the firmware's wheels, with the camera's mount. The
    /// one the planner, the explorer and the simulator are given.
    pub fn geometry(&self) -> RobotGeometry {
        self.robot
            .geometry(&self.firmware.kinematics, self.camera.mount)
    }

    /// Every field against its documented range (docs/config.md), named by its path in the
    /// file: checked at start and on every change, so the robot never runs on a typo.
    pub fn validate(&self) -> Result<(), InvalidSetting> {
        self.robot
            .validate()
            .map_err(|e| InvalidSetting::from(e.within("robot")))?;
        self.firmware
            .validate()
            .map_err(|e| InvalidSetting::from(e.within("firmware")))?;
        self.camera
            .mount
            .validate()
            .map_err(|e| InvalidSetting::from(e.within("camera.mount")))?;
        self.runtime.validate().map_err(|e| e.within("runtime"))?;
        self.sim
            .validate()
            .map_err(|e| InvalidSetting::from(e.within("sim")))?;
        self.camera
            .sim
            .validate()
            .map_err(|e| InvalidSetting::from(e.within("camera.sim")))?;
        self.perception
            .validate()
            .map_err(|e| InvalidSetting::from(e.within("perception")))
    }

    /// Saves the configuration into the file at `path` (through a symlink to its target),
    /// atomically: the values that differ from what the file says now are written in place,
    /// everything else in the file is kept as it is. A missing file is created with only what
    /// differs from the defaults; a file that is not a valid configuration is left alone.
    pub fn save(&self, path: &Path) -> Result<(), ConfigError> {
        let _one_writer = SAVES.lock().unwrap_or_else(PoisonError::into_inner);
        let text = match read_text(path) {
            Ok(text) => text,
            Err(FileError::Read { source, .. }) if source.kind() == io::ErrorKind::NotFound => {
                String::new()
            }
            Err(e) => return Err(e.into()),
        };
        let mut document: DocumentMut = text
            .parse()
            .map_err(|e: toml_edit::TomlError| invalid(path, &text, e.span(), e.message()))?;
        let on_disk: RobotConfig =
            toml::from_str(&text).map_err(|e| invalid(path, &text, e.span(), e.message()))?;
        apply_changes(
            document.as_table_mut(),
            Kind::Standard,
            &[],
            &as_tree(&on_disk)?,
            &as_tree(self)?,
        );
        let mut edited = document.to_string();
        if text.trim().is_empty() {
            edited.insert_str(0, NEW_FILE_HEADER);
        }
        match Self::parse(&edited) {
            Ok(read_back) if read_back == *self => {}
            Ok(_) => {
                return Err(ConfigError::NotSaved {
                    path: path.to_path_buf(),
                    reason: "the edited file would read back differently".into(),
                })
            }
            Err(e) => {
                return Err(ConfigError::NotSaved {
                    path: path.to_path_buf(),
                    reason: format!("the edited file would not read back: {e:#}"),
                })
            }
        }
        write_atomically(path, edited.as_bytes())?;
        Ok(())
    }
}

/// The first line of a configuration file that a save creates.
const NEW_FILE_HEADER: &str =
    "# botlab's robot configuration; settings not given here take their defaults.\n";

/// A configuration as a TOML tree, with its numbers as the file would spell them (an `f32`
/// gain of 0.55 stays 0.55, not 0.550000011920929).
fn as_tree(config: &RobotConfig) -> Result<toml::Table, ConfigError> {
    let text = toml::to_string(config).map_err(|e| ConfigError::Encode(e.to_string()))?;
    toml::from_str(&text).map_err(|e| ConfigError::Encode(e.to_string()))
}

/// How a table is written in the user's document; a table added inside it is written alike.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Kind {
    /// `[a.b]`.
    Standard,
    /// `b.c = 1` inside `[a]`.
    Dotted,
    /// `b = { c = 1 }`.
    Inline,
}

/// The kind of a table item of the document, if it is one.
fn kind_of(item: &Item) -> Option<Kind> {
    match item {
        Item::Table(t) if t.is_dotted() => Some(Kind::Dotted),
        Item::Table(_) => Some(Kind::Standard),
        Item::Value(toml_edit::Value::InlineTable(t)) if t.is_dotted() => Some(Kind::Dotted),
        Item::Value(toml_edit::Value::InlineTable(_)) => Some(Kind::Inline),
        _ => None,
    }
}

/// An empty table of that kind; a standard one prints no header until it holds values.
fn empty_table(kind: Kind) -> Item {
    match kind {
        Kind::Standard | Kind::Dotted => {
            let mut table = Table::new();
            table.set_implicit(true);
            table.set_dotted(kind == Kind::Dotted);
            Item::Table(table)
        }
        Kind::Inline => Item::Value(InlineTable::new().into()),
    }
}

/// Writes into `user`, the table at `path` of the user's document, written as `kind`, each
/// value where `new` differs from `old` (what the document means now, defaults filled in).
/// Untouched values keep their text, comments and place; a changed value keeps its comments.
/// A table the document lacks is added with the changed values only if its type takes the
/// others' defaults, else whole.
fn apply_changes(
    user: &mut dyn TableLike,
    kind: Kind,
    path: &[&str],
    old: &toml::Table,
    new: &toml::Table,
) {
    let no_table = toml::Table::new();
    for (key, value) in new {
        let before = old.get(key);
        if before == Some(value) {
            continue;
        }
        if let toml::Value::Table(new_table) = value {
            let old_table = before.and_then(toml::Value::as_table).unwrap_or(&no_table);
            let path = [path, &[key.as_str()]].concat();
            let inner = match user.get(key).and_then(kind_of) {
                Some(existing) => existing,
                None if takes_defaults(&path, old_table, new_table) => {
                    user.insert(key, empty_table(kind));
                    kind
                }
                None => {
                    user.insert(key, whole_table(new_table, kind));
                    continue;
                }
            };
            if let Some(table) = user.get_mut(key).and_then(Item::as_table_like_mut) {
                apply_changes(table, inner, &path, old_table, new_table);
            }
            continue;
        }
        let replacement = to_item(value, kind);
        match (user.get_mut(key), replacement) {
            (Some(Item::Value(existing)), Item::Value(mut replacement)) => {
                *replacement.decor_mut() = existing.decor().clone();
                *existing = replacement;
            }
            (Some(existing), replacement) => *existing = replacement,
            (None, replacement) => {
                user.insert(key, replacement);
            }
        }
    }
    for key in old.keys().filter(|key| !new.contains_key(*key)) {
        user.remove(key);
    }
}

/// Whether the table at `path` reads as a configuration with only its values that differ
/// from `old` (sub-tables whole): some types (a PID's gains) need all their fields.
fn takes_defaults(path: &[&str], old: &toml::Table, new: &toml::Table) -> bool {
    let changed: toml::Table = new
        .iter()
        .filter(|(key, value)| old.get(*key) != Some(*value))
        .map(|(key, value)| (key.clone(), value.clone()))
        .collect();
    let probe = path.iter().rev().fold(changed, |inner, key| {
        toml::Table::from_iter([(key.to_string(), toml::Value::Table(inner))])
    });
    toml::Value::Table(probe).try_into::<RobotConfig>().is_ok()
}

/// All of `table`, written as `kind`.
fn whole_table(table: &toml::Table, kind: Kind) -> Item {
    match kind {
        Kind::Standard => Item::Table(standard_table(table)),
        Kind::Dotted => {
            let mut table = standard_table(table);
            table.set_dotted(true);
            Item::Table(table)
        }
        Kind::Inline => Item::Value(to_value(&toml::Value::Table(table.clone()))),
    }
}

/// A value for a table written as `kind`: an array of tables is `[[a]]` sections in a
/// standard table, everything else a plain value.
fn to_item(value: &toml::Value, kind: Kind) -> Item {
    match value {
        toml::Value::Array(tables)
            if kind == Kind::Standard
                && !tables.is_empty()
                && tables.iter().all(toml::Value::is_table) =>
        {
            let mut array = ArrayOfTables::new();
            for table in tables.iter().filter_map(toml::Value::as_table) {
                array.push(standard_table(table));
            }
            Item::ArrayOfTables(array)
        }
        value => Item::Value(to_value(value)),
    }
}

/// A `[section]` with `table`'s contents, its sub-tables as sections too.
fn standard_table(table: &toml::Table) -> Table {
    let mut out = Table::new();
    for (key, value) in table {
        let item = match value {
            toml::Value::Table(inner) => Item::Table(standard_table(inner)),
            value => to_item(value, Kind::Standard),
        };
        out.insert(key, item);
    }
    out
}

/// A TOML value as the document's value type, without decoration.
fn to_value(value: &toml::Value) -> toml_edit::Value {
    match value {
        toml::Value::String(s) => s.as_str().into(),
        toml::Value::Integer(i) => (*i).into(),
        toml::Value::Float(f) => (*f).into(),
        toml::Value::Boolean(b) => (*b).into(),
        toml::Value::Datetime(d) => (*d).into(),
        toml::Value::Array(items) => toml_edit::Value::Array(items.iter().map(to_value).collect()),
        toml::Value::Table(table) => toml_edit::Value::InlineTable(
            table
                .iter()
                .map(|(key, value)| (key.as_str(), to_value(value)))
                .collect(),
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_defaults_survive_a_round_trip_through_toml() {
        let config = RobotConfig::default();
        let text = toml::to_string_pretty(&config).expect("encodes");
        let back: RobotConfig = toml::from_str(&text).expect("decodes");
        assert_eq!(back, config);
    }

    #[test]
    fn a_partial_file_takes_defaults_and_unknown_fields_are_refused() {
        let c: RobotConfig =
            toml::from_str("[firmware.controller.wheel]\nkp = 0.5\nki = 0.1\nkd = 0.0\n")
                .expect("partial");
        assert_eq!(c.firmware.controller.wheel.kp, 0.5);
        assert_eq!(
            c.firmware.controller.angular,
            RobotConfig::default().firmware.controller.angular
        );
        assert!(toml::from_str::<RobotConfig>("[firmware]\nwheel_size = 3\n").is_err());
    }

    #[test]
    fn a_missing_file_is_the_defaults_and_a_bad_one_names_itself() {
        let dir = std::env::temp_dir().join(format!("botlab-config-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let missing = dir.join("none.toml");
        assert_eq!(
            RobotConfig::load(&missing).expect("defaults"),
            RobotConfig::default()
        );
        let bad = dir.join("bad.toml");
        std::fs::write(&bad, "[runtime]\nmap_size_m = \"big\"\n").expect("write");
        let err = format!("{:#}", RobotConfig::load(&bad).expect_err("invalid"));
        assert!(err.contains("bad.toml"), "{err}");
        let good = dir.join("good.toml");
        RobotConfig::default().save(&good).expect("saves");
        assert_eq!(
            RobotConfig::load(&good).expect("loads"),
            RobotConfig::default()
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn the_defaults_are_within_every_range() {
        assert_eq!(RobotConfig::default().validate(), Ok(()));
    }

    #[test]
    fn a_value_out_of_range_is_refused_naming_its_field() {
        for (text, field) in [
            (
                "[runtime]\ncontrol_period_s = 0\n",
                "runtime.control_period_s",
            ),
            (
                "[runtime]\nteleop_timeout_s = -1\n",
                "runtime.teleop_timeout_s",
            ),
            (
                "[runtime]\nteleop_max_speed_mps = 100\n",
                "runtime.teleop_max_speed_mps",
            ),
            (
                "[firmware.controller.wheel]\nkp = 1e9\nki = 0\nkd = 0\n",
                "firmware.controller.wheel.kp",
            ),
            (
                "[runtime.navigation.motion.pure_pursuit]\nforward_gain_per_s = -1e308\n",
                "runtime.navigation.motion.pure_pursuit.forward_gain_per_s",
            ),
            (
                "[runtime.navigation.motion.pid.heading_pid]\nkp = 1e308\n",
                "runtime.navigation.motion.pid.heading_pid.kp",
            ),
            (
                "[sim.lidar]\nbeams_per_rotation = 0\n",
                "sim.lidar.beams_per_rotation",
            ),
        ] {
            let err = RobotConfig::parse(text).expect_err(text).to_string();
            assert!(
                err.starts_with(&format!("{field} = ")) && err.contains("outside its range"),
                "{text}: {err}"
            );
        }
    }

    #[test]
    fn the_default_robot_is_the_mbot_classic_and_the_runtime_knows_it() {
        let config = RobotConfig::default();
        assert_eq!(config.geometry(), RobotGeometry::default());
        assert_eq!(config.runtime.navigation.robot, RobotGeometry::default());
        let clearance_m = config.runtime.exploration.frontiers.clearance_m;
        assert!((clearance_m - 0.18).abs() < 1e-12, "{clearance_m}");
    }

    #[test]
    fn the_files_robot_reaches_navigation_exploration_and_the_geometry() {
        let config = RobotConfig::parse(
            "[robot]\nradius_m = 0.12\n\
             [robot.lidar]\nposition_m = [0.02, 0.0]\n\
             [firmware.kinematics]\nbase_radius_m = 0.09\n\
             [runtime.navigation.planner]\nmargin_m = 0.05\nmin_clearance_m = 0.18\n",
        )
        .expect("valid");
        let geometry = config.geometry();
        assert_eq!(geometry.radius_m, 0.12);
        assert_eq!(geometry.lidar.position_m, [0.02, 0.0]);
        assert_eq!(geometry.wheel_base_m, 2.0 * f64::from(0.09f32));
        assert_eq!(geometry.camera, config.camera.mount);
        assert_eq!(config.runtime.navigation.robot, geometry);
        let clearance_m = config.runtime.exploration.frontiers.clearance_m;
        assert!((clearance_m - 0.17).abs() < 1e-12, "{clearance_m}");
    }

    #[test]
    fn a_moved_field_is_refused_naming_it_its_line_and_where_it_went() {
        let dir = temp_dir("moved");
        for (text, field, at, instead) in [
            (
                "# tuned\n[runtime.navigation.planner]\nrobot_radius_m = 0.2\n",
                "runtime.navigation.planner.robot_radius_m",
                "line 3, column 1",
                "runtime.navigation.planner.margin_m",
            ),
            (
                "[runtime]\nexploration.frontiers.robot_radius_m = 0.2\n",
                "runtime.exploration.frontiers.robot_radius_m",
                "line 2, column 23",
                "robot.radius_m",
            ),
            (
                "sim = { seed = 3, robot_radius_m = 0.12 }\n",
                "sim.robot_radius_m",
                "line 1, column 19",
                "robot.radius_m",
            ),
        ] {
            let path = dir.join("robot.toml");
            std::fs::write(&path, text).expect("write");
            let err = format!("{:#}", RobotConfig::load(&path).expect_err(field));
            assert!(
                err.contains(&format!("{}, {at}", path.display()))
                    && err.contains(&format!("`{field}` has moved"))
                    && err.contains(instead),
                "{err}"
            );
        }
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_planner_the_robot_does_not_fit_is_refused_at_load_naming_the_field() {
        // 0.2 m of robot and the 0.08 m margin: the penalty's 0.19 m floor is inside it.
        let err = RobotConfig::parse("[robot]\nradius_m = 0.2\n")
            .expect_err("refused")
            .to_string();
        assert_eq!(
            err,
            "runtime.navigation.planner.min_clearance_m = 0.19 is outside its range 0.28…2"
        );
    }

    #[test]
    fn a_bad_slam_setting_is_named_inside_the_runtime_section() {
        let err = RobotConfig::parse("[runtime.slam.sensor]\nbeam_stride = 0\n")
            .expect_err("refused")
            .to_string();
        assert!(
            err.starts_with("runtime.slam: ") && err.contains("sensor.beam_stride"),
            "{err}"
        );
    }

    #[test]
    fn a_footprint_outside_the_robots_radius_is_refused_naming_its_field() {
        let err = RobotConfig::parse("[robot]\nfootprint_m = [[0.2, 0], [0, 0.05], [0, -0.05]]\n")
            .expect_err("a corner 0.2 m out")
            .to_string();
        assert!(err.starts_with("robot.footprint_m = 0.2 "), "{err}");
    }

    /// Every field of the file, as `section.field` paths.
    fn leaf_paths(value: &toml::Value, prefix: &str, out: &mut Vec<String>) {
        match value {
            toml::Value::Table(t) => {
                for (k, v) in t {
                    let path = if prefix.is_empty() {
                        k.clone()
                    } else {
                        format!("{prefix}.{k}")
                    };
                    leaf_paths(v, &path, out);
                }
            }
            toml::Value::Array(items) if items.iter().all(toml::Value::is_table) => {
                for item in items {
                    leaf_paths(item, prefix, out);
                }
            }
            _ => out.push(prefix.to_string()),
        }
    }

    #[test]
    fn every_field_has_its_range_in_the_docs() {
        let docs = include_str!("../../docs/config.md");
        let defaults = toml::Value::try_from(RobotConfig::default()).expect("encodes");
        let mut paths = Vec::new();
        leaf_paths(&defaults, "", &mut paths);
        let missing: Vec<&String> = paths
            .iter()
            .filter(|p| !docs.contains(&format!("`{p}`")))
            .collect();
        assert!(missing.is_empty(), "not in docs/config.md: {missing:?}");
    }

    /// Fields whose documented range is any number: nothing to refuse.
    const ANY_VALUE: [&str; 4] = [
        "runtime.slam.loop_closure.min_score",
        "runtime.slam.loop_closure.ambiguity_margin",
        "runtime.slam.loop_closure.ambiguity_radius_m",
        "runtime.slam.loop_closure.max_range_m",
    ];

    /// Sets every number at `path` (in every table of an array of tables on the way) to NaN;
    /// whether there was one.
    fn spoil(value: &mut toml::Value, path: &[&str]) -> bool {
        match (value, path) {
            (toml::Value::Float(f), []) => {
                *f = f64::NAN;
                true
            }
            (toml::Value::Array(items), path) => {
                let mut spoilt = false;
                for item in items {
                    spoilt |= spoil(item, path);
                }
                spoilt
            }
            (toml::Value::Table(table), [key, rest @ ..]) => {
                table.get_mut(*key).is_some_and(|v| spoil(v, rest))
            }
            _ => false,
        }
    }

    #[test]
    fn every_number_of_the_file_is_checked_and_a_bad_one_named() {
        let defaults = toml::Value::try_from(RobotConfig::default()).expect("encodes");
        let mut paths = Vec::new();
        leaf_paths(&defaults, "", &mut paths);
        let mut checked = 0;
        for path in paths.iter().filter(|p| !ANY_VALUE.contains(&p.as_str())) {
            let mut spoilt = defaults.clone();
            let keys: Vec<&str> = path.split('.').collect();
            if !spoil(&mut spoilt, &keys) {
                continue;
            }
            let text = toml::to_string(&spoilt).expect("encodes");
            let err = match RobotConfig::parse(&text) {
                Ok(_) => panic!("{path} = NaN is accepted"),
                Err(e) => e.to_string().replace("[0]", "").replace("[1]", ""),
            };
            // SLAM names its fields by its own rules, inside its section; a wheel's
            // calibration is checked as a whole, all zero (uncalibrated) or each line in range.
            let named = if path.starts_with("runtime.slam.") {
                err.starts_with("runtime.slam: ")
            } else if path.starts_with("firmware.calibration.") {
                err.starts_with("firmware.calibration.")
            } else {
                err.starts_with(&format!("{path} = "))
            };
            assert!(named, "{path}: {err}");
            checked += 1;
        }
        assert!(checked > 150, "only {checked} numbers");
    }

    /// A directory of the test's own, emptied first.
    fn temp_dir(test: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("botlab-config-{}-{test}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("temp dir");
        dir
    }

    const USER_FILE: &str = "# Tuned on the lab's carpet.\n\
                             [firmware.controller.wheel]\n\
                             kp = 0.3 # from the step response\n\
                             ki = 0.1\n\
                             kd = 0.0\n";

    #[test]
    fn a_save_rewrites_only_the_changed_values_and_keeps_the_comments() {
        let dir = temp_dir("comments");
        let path = dir.join("robot.toml");
        std::fs::write(&path, USER_FILE).expect("write");
        let mut config = RobotConfig::load(&path).expect("loads");
        config.firmware.controller.wheel.kp = 0.55;
        config.firmware.controller.angular.kd = 0.002;
        config.save(&path).expect("saves");
        let text = std::fs::read_to_string(&path).expect("readable");
        assert_eq!(
            text,
            "# Tuned on the lab's carpet.\n\
             [firmware.controller.wheel]\n\
             kp = 0.55 # from the step response\n\
             ki = 0.1\n\
             kd = 0.0\n\
             \n\
             [firmware.controller.angular]\n\
             kp = 0.15\n\
             ki = 0.0\n\
             kd = 0.002\n"
        );
        assert_eq!(RobotConfig::load(&path).expect("reloads"), config);
        // Saving what the file already says changes nothing.
        config.save(&path).expect("saves");
        assert_eq!(std::fs::read_to_string(&path).expect("readable"), text);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_save_into_inline_and_dotted_tables_keeps_their_layout() {
        let dir = temp_dir("layouts");
        let path = dir.join("robot.toml");
        let user = "[firmware.controller]\n\
                    wheel = { kp = 0.3, ki = 0.1, kd = 0.0 } # inline\n\
                    angular.kp = 0.2 # dotted\n\
                    angular.ki = 0.0\n\
                    angular.kd = 0.001\n";
        std::fs::write(&path, user).expect("write");
        let mut config = RobotConfig::load(&path).expect("loads");
        config.firmware.controller.wheel.kp = 0.4;
        config.firmware.controller.angular.kp = 0.25;
        config.save(&path).expect("saves");
        let text = std::fs::read_to_string(&path).expect("readable");
        assert_eq!(
            text,
            "[firmware.controller]\n\
             wheel = { kp = 0.4, ki = 0.1, kd = 0.0 } # inline\n\
             angular.kp = 0.25 # dotted\n\
             angular.ki = 0.0\n\
             angular.kd = 0.001\n"
        );
        assert_eq!(RobotConfig::load(&path).expect("reloads"), config);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_first_save_writes_only_the_tables_that_differ_from_the_defaults() {
        let dir = temp_dir("new");
        let path = dir.join("robot.toml");
        let mut config = RobotConfig::default();
        config.firmware.controller.wheel.kp = 0.55;
        config.save(&path).expect("saves");
        let text = std::fs::read_to_string(&path).expect("readable");
        assert_eq!(
            text,
            format!(
                "{NEW_FILE_HEADER}[firmware.controller.wheel]\nkp = 0.55\nki = 0.0\nkd = 0.01\n"
            )
        );
        assert_eq!(RobotConfig::load(&path).expect("reloads"), config);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_save_leaves_a_file_that_is_not_a_configuration_alone() {
        let dir = temp_dir("invalid");
        let path = dir.join("robot.toml");
        let broken = "[firmware.controller.wheel]\nkp = \"fast\"\n";
        std::fs::write(&path, broken).expect("write");
        let err = RobotConfig::default()
            .save(&path)
            .expect_err("not a configuration");
        assert!(format!("{err:#}").contains("line 2"), "{err:#}");
        assert_eq!(std::fs::read_to_string(&path).expect("readable"), broken);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_blank_or_unparsable_file_is_refused_naming_the_file_and_the_line() {
        let dir = temp_dir("refused");
        for (name, text, at) in [
            ("empty.toml", "", "line 1"),
            ("blank.toml", " \n\t\n", "line 1"),
            (
                "syntax.toml",
                "# a comment\n[runtime]\nmap_size_m = = 3\n",
                "line 3, column 14",
            ),
            (
                "unknown.toml",
                "[firmware]\nwheel_size = 3\n",
                "line 2, column 1",
            ),
        ] {
            let path = dir.join(name);
            std::fs::write(&path, text).expect("write");
            let err = format!("{:#}", RobotConfig::load(&path).expect_err("refused"));
            assert!(
                err.contains(&format!("{}, {at}", path.display())),
                "{name}: {err}"
            );
        }
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_table_added_inside_an_inline_or_dotted_table_is_written_alike() {
        let dir = temp_dir("added");
        let path = dir.join("robot.toml");
        for (user, added) in [
            (
                "[firmware]\ncontroller = { wheel = { kp = 0.3, ki = 0.1, kd = 0.0 } }\n",
                "angular = { kp = 0.15, ki = 0.0, kd = 0.002 }",
            ),
            (
                "[firmware]\ncontroller.wheel.kp = 0.3\ncontroller.wheel.ki = 0.1\ncontroller.wheel.kd = 0.0\n",
                "controller.angular.kd = 0.002",
            ),
        ] {
            std::fs::write(&path, user).expect("write");
            let mut config = RobotConfig::load(&path).expect("loads");
            config.firmware.controller.angular.kd = 0.002;
            config.save(&path).expect("saves");
            let text = std::fs::read_to_string(&path).expect("readable");
            assert!(text.contains(added), "{added:?} in:\n{text}");
            assert_eq!(RobotConfig::load(&path).expect("reloads"), config, "{text}");
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}
