//! Foxglove's well-known scene messages in the MCAP file, JSON encoded, each channel with
//! Foxglove's own JSON schema (`schemas/foxglove/`, copied from the foxglove-sdk repository),
//! so Foxglove's 3D panel draws the flight. One set per log row (every `log_every` states,
//! 10 ms in the paper's scenarios), from the row's values, so the scene shows what `log.csv`
//! says:
//!
//! - `/tf` (`foxglove.FrameTransform`): `world` to `body`, the body's position and attitude;
//! - `/pose` (`foxglove.PoseInFrame`): the same pose in `world`;
//! - `/scene/vectors` (`foxglove.SceneUpdate`): entities `r_star`, an arrow from the body to the
//!   closest curve point `r*` (its length is `|D|`), and `field`, the field `F` as an arrow from
//!   the body (1 m drawn per m/s);
//! - `/scene/curve`: entity `curve`, a line strip of the curve at the row's time, re-sampled
//!   every 0.1 s of plant time if the curve moves, every 1 s if not;
//! - `/flight` (`igc.Flight`, this project's): the row's `|D|`, speed, obstacle distance,
//!   mode, failsafe and Lyapunov functions, for the layout's plots (`docs/foxglove-layout.json`);
//! - `/scene/obstacles`: entities `obstacle/<i>` (index in the scenario), their solids at their
//!   poses (hulls and meshes as triangle lists), re-sent on the same periods.
//!
//! Geometry comes from `igc::scene` (pure); this file only chooses colours and sizes and
//! writes the JSON. Every time is plant time: `log_time`, `publish_time` and each message's
//! `timestamp` are `epoch_ns + t`, see [`plant_ns`].

use igc::log::LogRow;
use igc::scene::{self, Arrow, Piece, Pose, Scene};
use igc::{UnitQuaternion, Vector3};
use igc_runtime::error::Res;
use serde::Serialize;
use std::collections::BTreeMap;

use crate::files::Spool;
use crate::live::{ChannelSpec, Live};

/// Index of the first scene channel among the live view's (after the four raw topics).
const LIVE_FIRST: usize = 4;

pub const FRAME_TRANSFORM_SCHEMA: &[u8] = include_bytes!("../schemas/foxglove/FrameTransform.json");
pub const POSE_IN_FRAME_SCHEMA: &[u8] = include_bytes!("../schemas/foxglove/PoseInFrame.json");
pub const SCENE_UPDATE_SCHEMA: &[u8] = include_bytes!("../schemas/foxglove/SceneUpdate.json");

pub const WORLD: &str = "world";
pub const BODY: &str = "body";

/// The MCAP time of plant time `t` (s): `epoch_ns` plus `t` in whole ns. With the epoch the
/// wall clock at the recording's start, Foxglove shows the flight's date and plays it at the
/// flight's pace (1 s of plant time per second), whatever the clock of the run.
pub fn plant_ns(epoch_ns: u64, t: f64) -> u64 {
    if t.is_finite() && t > 0.0 {
        epoch_ns.saturating_add((t * 1e9).round() as u64)
    } else {
        epoch_ns
    }
}

#[derive(Serialize, Clone, Copy)]
struct Time {
    sec: u64,
    nsec: u32,
}

impl Time {
    fn of(ns: u64) -> Time {
        Time {
            sec: ns / 1_000_000_000,
            nsec: (ns % 1_000_000_000) as u32,
        }
    }
}

#[derive(Serialize)]
struct Duration {
    sec: i64,
    nsec: u32,
}

#[derive(Serialize, Clone, Copy)]
struct V3 {
    x: f64,
    y: f64,
    z: f64,
}

impl From<Vector3<f64>> for V3 {
    fn from(v: Vector3<f64>) -> V3 {
        V3 {
            x: v.x,
            y: v.y,
            z: v.z,
        }
    }
}

/// Foxglove's quaternion order: x, y, z, w.
#[derive(Serialize, Clone, Copy)]
struct Quat {
    x: f64,
    y: f64,
    z: f64,
    w: f64,
}

impl From<UnitQuaternion<f64>> for Quat {
    fn from(q: UnitQuaternion<f64>) -> Quat {
        Quat {
            x: q.i,
            y: q.j,
            z: q.k,
            w: q.w,
        }
    }
}

impl Quat {
    /// From the log's `[w, x, y, z]`.
    fn of_wxyz(q: [f64; 4]) -> Quat {
        Quat {
            x: q[1],
            y: q[2],
            z: q[3],
            w: q[0],
        }
    }
}

#[derive(Serialize, Clone, Copy)]
struct FPose {
    position: V3,
    orientation: Quat,
}

impl From<Pose> for FPose {
    fn from(p: Pose) -> FPose {
        FPose {
            position: p.position.into(),
            orientation: p.orientation.into(),
        }
    }
}

const IDENTITY: FPose = FPose {
    position: V3 {
        x: 0.0,
        y: 0.0,
        z: 0.0,
    },
    orientation: Quat {
        x: 0.0,
        y: 0.0,
        z: 0.0,
        w: 1.0,
    },
};

#[derive(Serialize, Clone, Copy)]
struct Color {
    r: f64,
    g: f64,
    b: f64,
    a: f64,
}

const CURVE_COLOR: Color = Color {
    r: 0.1,
    g: 0.8,
    b: 0.2,
    a: 1.0,
};
const OBSTACLE_COLOR: Color = Color {
    r: 0.9,
    g: 0.2,
    b: 0.15,
    a: 0.6,
};
const R_STAR_COLOR: Color = Color {
    r: 1.0,
    g: 0.8,
    b: 0.0,
    a: 1.0,
};
const FIELD_COLOR: Color = Color {
    r: 0.2,
    g: 0.4,
    b: 1.0,
    a: 1.0,
};

#[derive(Serialize)]
struct FrameTransform<'a> {
    timestamp: Time,
    parent_frame_id: &'a str,
    child_frame_id: &'a str,
    translation: V3,
    rotation: Quat,
}

#[derive(Serialize)]
struct PoseInFrame<'a> {
    timestamp: Time,
    frame_id: &'a str,
    pose: FPose,
}

/// `/flight`: what the paper plots, one per log row. A non-finite value (no obstacle: the
/// distance is infinite) is `null`.
#[derive(Serialize)]
struct Flight {
    t: f64,
    dist: f64,
    speed: f64,
    obs_dist: Option<f64>,
    mode: u8,
    failsafe: igc::failsafe::Code,
    v_pv: f64,
    v_ow: f64,
}

pub const FLIGHT_SCHEMA: &str = r#"{"title":"igc.Flight","description":"One log row's plotted values: plant time t (s), |D| (m), speed (m/s), distance to the nearest obstacle (m, null without obstacles), field mode (0 follow, 1 blend, 2 avoid), failsafe code, Lyapunov functions V_pv and V_ow","type":"object","properties":{"t":{"type":"number"},"dist":{"type":["number","null"]},"speed":{"type":["number","null"]},"obs_dist":{"type":["number","null"]},"mode":{"type":"integer"},"failsafe":{"type":"integer"},"v_pv":{"type":["number","null"]},"v_ow":{"type":["number","null"]}},"required":["t","dist","speed","obs_dist","mode","failsafe","v_pv","v_ow"]}"#;

#[derive(Serialize)]
struct ArrowPrimitive {
    pose: FPose,
    shaft_length: f64,
    shaft_diameter: f64,
    head_length: f64,
    head_diameter: f64,
    color: Color,
}

#[derive(Serialize)]
struct CubePrimitive {
    pose: FPose,
    size: V3,
    color: Color,
}

#[derive(Serialize)]
struct SpherePrimitive {
    pose: FPose,
    size: V3,
    color: Color,
}

#[derive(Serialize)]
struct CylinderPrimitive {
    pose: FPose,
    size: V3,
    bottom_scale: f64,
    top_scale: f64,
    color: Color,
}

#[derive(Serialize)]
struct LinePrimitive {
    /// 0: LINE_STRIP.
    r#type: u8,
    pose: FPose,
    thickness: f64,
    scale_invariant: bool,
    points: Vec<V3>,
    color: Color,
    colors: [Color; 0],
    indices: [u32; 0],
}

#[derive(Serialize)]
struct TriangleListPrimitive {
    pose: FPose,
    points: Vec<V3>,
    color: Color,
    colors: [Color; 0],
    indices: [u32; 0],
}

#[derive(Serialize)]
struct SceneEntity<'a> {
    timestamp: Time,
    frame_id: &'a str,
    id: String,
    /// Zero: stays until replaced (the same id on the same topic).
    lifetime: Duration,
    frame_locked: bool,
    metadata: [(); 0],
    arrows: Vec<ArrowPrimitive>,
    cubes: Vec<CubePrimitive>,
    spheres: Vec<SpherePrimitive>,
    cylinders: Vec<CylinderPrimitive>,
    lines: Vec<LinePrimitive>,
    triangles: Vec<TriangleListPrimitive>,
    texts: [(); 0],
    models: [(); 0],
}

impl SceneEntity<'_> {
    fn new(timestamp: Time, id: String) -> SceneEntity<'static> {
        SceneEntity {
            timestamp,
            frame_id: WORLD,
            id,
            lifetime: Duration { sec: 0, nsec: 0 },
            frame_locked: false,
            metadata: [],
            arrows: Vec::new(),
            cubes: Vec::new(),
            spheres: Vec::new(),
            cylinders: Vec::new(),
            lines: Vec::new(),
            triangles: Vec::new(),
            texts: [],
            models: [],
        }
    }
}

#[derive(Serialize)]
struct SceneUpdate<'a> {
    deletions: [(); 0],
    entities: Vec<SceneEntity<'a>>,
}

fn arrow_primitive(a: Arrow, color: Color) -> ArrowPrimitive {
    // The head a quarter of the arrow, at most 0.3 m: short vectors stay arrows.
    let head_length = (0.25 * a.length).min(0.3);
    ArrowPrimitive {
        pose: FPose {
            position: a.tail.into(),
            orientation: a.orientation.into(),
        },
        shaft_length: a.length - head_length,
        shaft_diameter: 0.04,
        head_length,
        head_diameter: 0.12,
        color,
    }
}

/// Obstacle `i`'s entity at `t`.
fn obstacle_entity(scene: &Scene, i: usize, t: f64, ts: Time) -> SceneEntity<'static> {
    let mut e = SceneEntity::new(ts, format!("obstacle/{i}"));
    for piece in scene.obstacle_pieces(i, t) {
        match piece {
            Piece::Sphere { pose, radius } => e.spheres.push(SpherePrimitive {
                pose: pose.into(),
                size: Vector3::repeat(2.0 * radius).into(),
                color: OBSTACLE_COLOR,
            }),
            Piece::Cuboid { pose, half_extents } => e.cubes.push(CubePrimitive {
                pose: pose.into(),
                size: (2.0 * half_extents).into(),
                color: OBSTACLE_COLOR,
            }),
            Piece::Cylinder {
                pose,
                half_height,
                radius,
            } => e.cylinders.push(CylinderPrimitive {
                pose: pose.into(),
                size: Vector3::new(2.0 * radius, 2.0 * radius, 2.0 * half_height).into(),
                bottom_scale: 1.0,
                top_scale: 1.0,
                color: OBSTACLE_COLOR,
            }),
            Piece::Triangles { pose, triangles } => e.triangles.push(TriangleListPrimitive {
                pose: pose.into(),
                points: triangles.iter().flatten().map(|&p| p.into()).collect(),
                color: OBSTACLE_COLOR,
                colors: [],
                indices: [],
            }),
        }
    }
    e
}

/// The channels of the scene messages and what was last re-sent when.
pub struct SceneWriter {
    scene: Scene,
    epoch_ns: u64,
    /// `/tf`, `/pose`, `/scene/vectors`, `/scene/curve`, `/scene/obstacles`, `/flight`.
    channels: [u16; 6],
    sequence: [u32; 6],
    last_curve: Option<f64>,
    last_obstacles: Option<f64>,
}

const TF: usize = 0;
const POSE: usize = 1;
const VECTORS: usize = 2;
const CURVE: usize = 3;
const OBSTACLES: usize = 4;
const FLIGHT: usize = 5;

pub const TOPICS: [&str; 6] = [
    "/tf",
    "/pose",
    "/scene/vectors",
    "/scene/curve",
    "/scene/obstacles",
    "/flight",
];

/// The scene channels as the MCAP file has them, for the live view.
pub fn channel_specs() -> Vec<ChannelSpec> {
    let schemas: [(&str, &[u8]); 6] = [
        ("foxglove.FrameTransform", FRAME_TRANSFORM_SCHEMA),
        ("foxglove.PoseInFrame", POSE_IN_FRAME_SCHEMA),
        ("foxglove.SceneUpdate", SCENE_UPDATE_SCHEMA),
        ("foxglove.SceneUpdate", SCENE_UPDATE_SCHEMA),
        ("foxglove.SceneUpdate", SCENE_UPDATE_SCHEMA),
        ("igc.Flight", FLIGHT_SCHEMA.as_bytes()),
    ];
    TOPICS
        .iter()
        .zip(schemas)
        .map(|(topic, (name, schema))| ChannelSpec {
            topic: topic.to_string(),
            schema_name: name.to_string(),
            schema: schema.to_vec(),
        })
        .collect()
}

impl SceneWriter {
    /// Adds the schemas and channels to `writer`.
    pub fn new(writer: &mut mcap::Writer<Spool>, scene: Scene, epoch_ns: u64) -> Res<SceneWriter> {
        // The same schema name and bytes are one schema record (the writer reuses it).
        let mut channels = [0u16; 6];
        for (i, spec) in channel_specs().iter().enumerate() {
            let schema = writer.add_schema(&spec.schema_name, "jsonschema", &spec.schema)?;
            channels[i] = writer.add_channel(schema, &spec.topic, "json", &BTreeMap::new())?;
        }
        Ok(SceneWriter {
            scene,
            epoch_ns,
            channels,
            sequence: [0; 6],
            last_curve: None,
            last_obstacles: None,
        })
    }

    #[allow(clippy::too_many_arguments)]
    fn write<T: Serialize>(
        &mut self,
        writer: &mut mcap::Writer<Spool>,
        scratch: &mut Vec<u8>,
        live: &mut Option<Live>,
        channel: usize,
        ns: u64,
        msg: &T,
    ) -> Res<()> {
        scratch.clear();
        serde_json::to_writer(&mut *scratch, msg)?;
        writer.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: self.channels[channel],
                sequence: self.sequence[channel],
                log_time: ns,
                publish_time: ns,
            },
            scratch,
        )?;
        if let Some(live) = live {
            live.log(LIVE_FIRST + channel, scratch, ns);
        }
        self.sequence[channel] = self.sequence[channel].wrapping_add(1);
        Ok(())
    }

    /// The scene messages of one log row.
    pub fn row(
        &mut self,
        writer: &mut mcap::Writer<Spool>,
        scratch: &mut Vec<u8>,
        live: &mut Option<Live>,
        row: &LogRow,
    ) -> Res<()> {
        let t = row.t;
        let ns = plant_ns(self.epoch_ns, t);
        let ts = Time::of(ns);
        let translation = V3 {
            x: row.p[0],
            y: row.p[1],
            z: row.p[2],
        };
        let rotation = Quat::of_wxyz(row.q);
        let tf = FrameTransform {
            timestamp: ts,
            parent_frame_id: WORLD,
            child_frame_id: BODY,
            translation,
            rotation,
        };
        self.write(writer, scratch, live, TF, ns, &tf)?;
        let pose = PoseInFrame {
            timestamp: ts,
            frame_id: WORLD,
            pose: FPose {
                position: translation,
                orientation: rotation,
            },
        };
        self.write(writer, scratch, live, POSE, ns, &pose)?;
        let flight = Flight {
            t,
            dist: row.dist,
            speed: row.speed,
            obs_dist: row.obs_dist.is_finite().then_some(row.obs_dist),
            mode: row.mode,
            failsafe: row.failsafe,
            v_pv: row.v_pv,
            v_ow: row.v_ow,
        };
        self.write(writer, scratch, live, FLIGHT, ns, &flight)?;
        self.vectors(writer, scratch, live, row)?;
        self.moving_parts(writer, scratch, live, t)
    }

    /// The arrows of a row: to the closest point `r*`, and the field `F`.
    fn vectors(
        &mut self,
        writer: &mut mcap::Writer<Spool>,
        scratch: &mut Vec<u8>,
        live: &mut Option<Live>,
        row: &LogRow,
    ) -> Res<()> {
        let ns = plant_ns(self.epoch_ns, row.t);
        let ts = Time::of(ns);
        let p = Vector3::from(row.p);
        let mut r_star = SceneEntity::new(ts, "r_star".into());
        r_star.arrows.extend(
            scene::arrow(p, Vector3::from(row.r_star) - p)
                .map(|a| arrow_primitive(a, R_STAR_COLOR)),
        );
        let mut field = SceneEntity::new(ts, "field".into());
        field.arrows.extend(
            scene::arrow(p, Vector3::from(row.field)).map(|a| arrow_primitive(a, FIELD_COLOR)),
        );
        let vectors = SceneUpdate {
            deletions: [],
            entities: vec![r_star, field],
        };
        self.write(writer, scratch, live, VECTORS, ns, &vectors)?;
        Ok(())
    }

    /// The curve and the obstacles, when they are due (at once, then as often as they move).
    fn moving_parts(
        &mut self,
        writer: &mut mcap::Writer<Spool>,
        scratch: &mut Vec<u8>,
        live: &mut Option<Live>,
        t: f64,
    ) -> Res<()> {
        let ns = plant_ns(self.epoch_ns, t);
        let ts = Time::of(ns);
        if scene::due(self.last_curve, t, self.scene.curve_moves()) {
            let mut curve = SceneEntity::new(ts, "curve".into());
            curve.lines.push(LinePrimitive {
                r#type: 0,
                pose: IDENTITY,
                thickness: 0.04,
                scale_invariant: false,
                points: self
                    .scene
                    .curve_strip(t)
                    .into_iter()
                    .map(V3::from)
                    .collect(),
                color: CURVE_COLOR,
                colors: [],
                indices: [],
            });
            let update = SceneUpdate {
                deletions: [],
                entities: vec![curve],
            };
            self.write(writer, scratch, live, CURVE, ns, &update)?;
            self.last_curve = Some(t);
        }
        if self.scene.obstacle_count() > 0
            && scene::due(self.last_obstacles, t, self.scene.obstacles_move())
        {
            let update = SceneUpdate {
                deletions: [],
                entities: (0..self.scene.obstacle_count())
                    .map(|i| obstacle_entity(&self.scene, i, t, ts))
                    .collect(),
            };
            self.write(writer, scratch, live, OBSTACLES, ns, &update)?;
            self.last_obstacles = Some(t);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plant_time_is_the_epoch_plus_whole_nanoseconds() {
        let epoch = 1_700_000_000_000_000_000;
        assert_eq!(plant_ns(epoch, 0.0), epoch);
        assert_eq!(plant_ns(epoch, 0.01), epoch + 10_000_000);
        assert_eq!(plant_ns(epoch, 100.0), epoch + 100_000_000_000);
        // 0.07 is 0.07000000000000000666 in binary: rounded, not truncated.
        assert_eq!(plant_ns(epoch, 7.0 * 0.01), epoch + 70_000_000);
        assert_eq!(plant_ns(epoch, f64::NAN), epoch);
        let t = Time::of(epoch + 1_500_000_000);
        assert_eq!((t.sec, t.nsec), (1_700_000_001, 500_000_000));
    }

    #[test]
    fn an_entity_carries_every_field_foxglove_requires() {
        let schema: serde_json::Value = serde_json::from_slice(SCENE_UPDATE_SCHEMA).unwrap();
        let entity = &schema["properties"]["entities"]["items"];
        let e = serde_json::to_value(SceneEntity::new(Time::of(5), "x".into())).unwrap();
        for key in entity["required"].as_array().unwrap() {
            assert!(e.get(key.as_str().unwrap()).is_some(), "{key} missing");
        }
        let a = arrow_primitive(
            scene::arrow(Vector3::zeros(), Vector3::new(0.0, 2.0, 0.0)).unwrap(),
            FIELD_COLOR,
        );
        assert!((a.shaft_length + a.head_length - 2.0).abs() < 1e-12);
        let a = serde_json::to_value(a).unwrap();
        for key in entity["properties"]["arrows"]["items"]["required"]
            .as_array()
            .unwrap()
        {
            assert!(a.get(key.as_str().unwrap()).is_some(), "{key} missing");
        }
    }
}
