//! The rules a scenario's values must keep beyond their types (signs, orderings, definiteness,
//! expressions), checked table by table in file order; the curve, the obstacles and the vehicle
//! are built on the way, once, so that what cannot be built is an error naming its key.

use super::Invalid;
use crate::curve::{check_expression, Curve};
use crate::obstacle::{Obstacle, ObstacleSet};
use crate::rotors::{RotorModel, MAX_ROTORS};
use crate::spec::{
    ControlSpec, CurveSpec, DisturbanceSpec, FailsafeSpec, FieldSpec, GainsSpec, HilSpec,
    InitialSpec, InputMode, ObstacleSpec, RatesSpec, RotorSpec, ScenarioSpec, ShapeSpec,
    Vec3Spec, VehicleSpec, YawSpec,
};
use crate::vehicle::{inertia_matrix, Vehicle};

/// Most samples of the global closest-point search: every guidance step may sample them all, so
/// beyond this a step takes milliseconds (and an absurd count, found by fuzzing, hung the
/// curve's construction).
pub const MAX_CURVE_SAMPLES: usize = 100_000;
/// Most RK4 sub-steps per plant step (each plant step runs them all, 1000 times a second).
pub const MAX_PLANT_SUBSTEPS: u32 = 1000;

/// Largest wall-clock budget or delay in `[failsafe]`, ms (one hour).
pub const MAX_WALL_BUDGET_MS: f64 = 3.6e6;

/// What the checks built.
pub(super) struct Parts {
    pub curve: Curve,
    pub obstacles: ObstacleSet,
    pub vehicle: Vehicle,
}

/// Checks every rule; the first one broken is the error. Builds the curve, the obstacles and
/// the vehicle.
pub(super) fn check(sc: &ScenarioSpec) -> Result<Parts, Invalid> {
    positive("duration", sc.duration)?;
    let vehicle = vehicle(&sc.vehicle)?;
    let curve = curve(&sc.curve)?;
    field(&sc.field)?;
    gains(&sc.gains, sc.control.mode)?;
    control(&sc.control)?;
    rates(&sc.rates)?;
    let obstacles = obstacles(&sc.obstacles)?;
    for (i, f) in sc.faults.iter().enumerate() {
        f.check()
            .map_err(|(key, message)| Invalid::new(format!("fault[{i}].{key}"), message))?;
    }
    disturbances(&sc.disturbances)?;
    positive("deadlines.inner_us", sc.deadlines.inner_us)?;
    positive("deadlines.outer_ms", sc.deadlines.outer_ms)?;
    hil(&sc.hil)?;
    failsafe(&sc.failsafe)?;
    initial(&sc.initial)?;
    Ok(Parts {
        curve,
        obstacles,
        vehicle,
    })
}

fn positive(key: &str, v: f64) -> Result<(), Invalid> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(Invalid::new(
            key,
            format!("must be positive and finite, got {v}"),
        ))
    }
}

fn non_negative(key: &str, v: f64) -> Result<(), Invalid> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(Invalid::new(
            key,
            format!("must be non-negative and finite, got {v}"),
        ))
    }
}

fn finite3(key: &str, v: &Vec3Spec) -> Result<(), Invalid> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(Invalid::new(key, format!("must be finite, got {v:?}")))
    }
}

fn vehicle(veh: &VehicleSpec) -> Result<Vehicle, Invalid> {
    positive("vehicle.mass", veh.mass)?;
    positive("vehicle.g", veh.g)?;
    positive("vehicle.rate_time_constant", veh.rate_time_constant)?;
    finite3("vehicle.inertia", &veh.inertia)?;
    finite3("vehicle.inertia_products", &veh.inertia_products)?;
    if inertia_matrix(veh.inertia, veh.inertia_products)
        .cholesky()
        .is_none()
    {
        return Err(Invalid::new(
            "vehicle.inertia",
            "inertia is not positive definite",
        ));
    }
    if let Some(r) = &veh.rotors {
        rotors(r)?;
    }
    Ok(Vehicle::from_spec(veh))
}

/// `[vehicle.rotors]`: a preset with its arm and moment, or explicit rotors (not both); the
/// limits and the lag; and a geometry that commands thrust, roll, pitch and yaw independently.
fn rotors(r: &RotorSpec) -> Result<(), Invalid> {
    if r.rotors.is_empty() {
        for (key, value) in [
            ("vehicle.rotors.arm_length", r.arm_length),
            ("vehicle.rotors.yaw_moment_per_force", r.yaw_moment_per_force),
        ] {
            let v = value.ok_or_else(|| {
                Invalid::new(
                    key,
                    "missing: a preset (`quad_plus` when `preset` is absent) needs `arm_length` \
                     and `yaw_moment_per_force`; or give [[vehicle.rotors.rotor]] tables",
                )
            })?;
            positive(key, v)?;
        }
    } else {
        rotor_tables(r)?;
    }
    non_negative("vehicle.rotors.time_constant", r.time_constant)?;
    if r.force_min.is_nan() || r.force_max.is_nan() || r.force_min >= r.force_max {
        return Err(Invalid::new(
            "vehicle.rotors.force_max",
            format!(
                "force_min < force_max violated: {} >= {}",
                r.force_min, r.force_max
            ),
        ));
    }
    let axes = RotorModel::from_spec(r).independent_axes();
    if axes < 4 {
        return Err(Invalid::new(
            if r.rotors.is_empty() {
                "vehicle.rotors"
            } else {
                "vehicle.rotors.rotor"
            },
            format!(
                "these rotors cannot command thrust, roll, pitch and yaw independently (the \
                 allocation matrix has rank {axes}, not 4): check the positions and the signs \
                 of km"
            ),
        ));
    }
    Ok(())
}

/// `[[vehicle.rotors.rotor]]` tables: 4 to [`MAX_ROTORS`] of them, instead of a preset, each
/// with a finite position and km and a non-zero finite axis.
fn rotor_tables(r: &RotorSpec) -> Result<(), Invalid> {
    for (key, given) in [
        ("vehicle.rotors.preset", r.preset.is_some()),
        ("vehicle.rotors.arm_length", r.arm_length.is_some()),
        (
            "vehicle.rotors.yaw_moment_per_force",
            r.yaw_moment_per_force.is_some(),
        ),
    ] {
        if given {
            return Err(Invalid::new(
                key,
                "not with [[vehicle.rotors.rotor]] tables, which give each rotor's position and km",
            ));
        }
    }
    if !(4..=MAX_ROTORS).contains(&r.rotors.len()) {
        return Err(Invalid::new(
            "vehicle.rotors.rotor",
            format!(
                "{} rotor tables: 4 to {MAX_ROTORS} are supported",
                r.rotors.len()
            ),
        ));
    }
    for (i, rotor) in r.rotors.iter().enumerate() {
        let key = |name: &str| format!("vehicle.rotors.rotor[{i}].{name}");
        finite3(&key("position_frd"), &rotor.position_frd)?;
        finite3(&key("axis_frd"), &rotor.axis_frd)?;
        let norm = rotor.axis_frd.iter().map(|a| a * a).sum::<f64>().sqrt();
        if !(norm > 1e-9 && norm.is_finite()) {
            return Err(Invalid::new(
                key("axis_frd"),
                format!("must be a direction, got {:?}", rotor.axis_frd),
            ));
        }
        if !rotor.km.is_finite() {
            return Err(Invalid::new(
                key("km"),
                format!("must be finite, got {}", rotor.km),
            ));
        }
    }
    Ok(())
}

fn curve(c: &CurveSpec) -> Result<Curve, Invalid> {
    if !(c.s_min.is_finite() && c.s_max.is_finite() && c.s_min < c.s_max) {
        return Err(Invalid::new(
            "curve.s_max",
            format!("s_min < s_max violated: {} >= {}", c.s_min, c.s_max),
        ));
    }
    if !(8..=MAX_CURVE_SAMPLES).contains(&c.samples) {
        return Err(Invalid::new(
            "curve.samples",
            format!("must be in 8..={MAX_CURVE_SAMPLES}, got {}", c.samples),
        ));
    }
    for (key, text) in [("curve.x", &c.x), ("curve.y", &c.y), ("curve.z", &c.z)] {
        check_expression(text).map_err(|m| Invalid::new(key, m))?;
    }
    // Expressions that parse can still fail to make a curve (a value or derivative that is not
    // finite on the range, a point, a closed curve that does not close): the error names the
    // component's key when the curve's message names the component.
    Curve::from_spec(c).map_err(|m| {
        let key = ["x", "y", "z"]
            .into_iter()
            .find(|n| m.starts_with(&format!("curve {n} ")))
            .map_or("curve".to_string(), |n| format!("curve.{n}"));
        Invalid::new(key, m)
    })
}

fn field(f: &FieldSpec) -> Result<(), Invalid> {
    positive("field.lambda", f.lambda)?;
    if !(f.lambda < f.d_in && f.d_in < f.d_in0 && f.d_in0.is_finite()) {
        return Err(Invalid::new(
            "field.d_in",
            format!(
                "lambda < d_in < d_in0 violated: {} < {} < {}",
                f.lambda, f.d_in, f.d_in0
            ),
        ));
    }
    if let Some(k) = f.k_g_obstacle {
        positive("field.k_g_obstacle", k)?;
    }
    positive("field.jacobian_step_p", f.jacobian_step_p)?;
    positive("field.jacobian_step_t", f.jacobian_step_t)?;
    positive("field.max_field_rate", f.max_field_rate)
}

fn gains(g: &GainsSpec, mode: InputMode) -> Result<(), Invalid> {
    positive("gains.v_r", g.v_r)?;
    positive("gains.k_g", g.k_g)?;
    non_negative("gains.k_p", g.k_p)?;
    non_negative("gains.k_vi", g.k_vi)?;
    positive("gains.k_v", g.k_v)?;
    positive("gains.k_o", g.k_o)?;
    non_negative("gains.k_wi", g.k_wi)?;
    if mode == InputMode::Torque {
        positive("gains.k_w", g.k_w)
    } else {
        non_negative("gains.k_w", g.k_w)
    }
}

fn control(ctl: &ControlSpec) -> Result<(), Invalid> {
    if !(ctl.max_tilt_deg > 0.0 && ctl.max_tilt_deg < 90.0) {
        return Err(Invalid::new(
            "control.max_tilt_deg",
            format!("must be in (0, 90), got {}", ctl.max_tilt_deg),
        ));
    }
    positive("control.min_accel", ctl.min_accel)?;
    if ctl.max_thrust.is_nan() || ctl.max_thrust <= 0.0 {
        return Err(Invalid::new("control.max_thrust", "must be positive"));
    }
    if let YawSpec::Fixed { psi_d } = ctl.yaw {
        if !psi_d.is_finite() {
            return Err(Invalid::new("control.yaw.psi_d", "must be finite"));
        }
    }
    Ok(())
}

fn rates(r: &RatesSpec) -> Result<(), Invalid> {
    positive("rates.plant_hz", r.plant_hz)?;
    positive("rates.outer_hz", r.outer_hz)?;
    let div = r.plant_hz / r.outer_hz;
    if (div - div.round()).abs() > 1e-9 || div < 1.0 {
        return Err(Invalid::new(
            "rates.outer_hz",
            format!(
                "plant_hz / outer_hz must be a whole number, got {}",
                r.plant_hz / r.outer_hz
            ),
        ));
    }
    if !(1..=MAX_PLANT_SUBSTEPS).contains(&r.plant_substeps) {
        return Err(Invalid::new(
            "rates.plant_substeps",
            format!(
                "must be in 1..={MAX_PLANT_SUBSTEPS}, got {}",
                r.plant_substeps
            ),
        ));
    }
    if r.log_every == 0 {
        return Err(Invalid::new("rates.log_every", "must be at least 1"));
    }
    Ok(())
}

fn obstacles(specs: &[ObstacleSpec]) -> Result<ObstacleSet, Invalid> {
    let mut built = Vec::with_capacity(specs.len());
    for (i, o) in specs.iter().enumerate() {
        let k = |name: &str| format!("obstacle[{i}].{name}");
        finite3(&k("position"), &o.position)?;
        finite3(&k("rotation"), &o.rotation)?;
        finite3(&k("velocity"), &o.velocity)?;
        shape(i, &o.shape)?;
        built.push(Obstacle::from_spec(o).map_err(|m| Invalid::new(k("shape"), m))?);
    }
    Ok(ObstacleSet::new(built))
}

/// The sizes and vertex indices of obstacle `i`'s shape.
fn shape(i: usize, shape: &ShapeSpec) -> Result<(), Invalid> {
    let k = |name: &str| format!("obstacle[{i}].{name}");
    match shape {
        ShapeSpec::Ball { radius } => positive(&k("shape.radius"), *radius)?,
        ShapeSpec::Cuboid { half_extents } => {
            for v in half_extents {
                positive(&k("shape.half_extents"), *v)?;
            }
        }
        ShapeSpec::Capsule {
            half_height,
            radius,
        }
        | ShapeSpec::Cylinder {
            half_height,
            radius,
        } => {
            positive(&k("shape.half_height"), *half_height)?;
            positive(&k("shape.radius"), *radius)?;
        }
        ShapeSpec::ConvexHull { points } => {
            if points.len() < 4 {
                return Err(Invalid::new(
                    k("shape.points"),
                    "a convex hull needs 4 points",
                ));
            }
        }
        ShapeSpec::TriMesh {
            vertices,
            triangles,
        } => {
            if triangles.is_empty() {
                return Err(Invalid::new(k("shape.triangles"), "no triangles"));
            }
            if let Some(bad) = triangles
                .iter()
                .flatten()
                .find(|&&i| i as usize >= vertices.len())
            {
                return Err(Invalid::new(
                    k("shape.triangles"),
                    format!("vertex index {bad} out of range ({})", vertices.len()),
                ));
            }
        }
    }
    Ok(())
}

fn disturbances(specs: &[DisturbanceSpec]) -> Result<(), Invalid> {
    for (i, d) in specs.iter().enumerate() {
        let k = |name: &str| format!("disturbance[{i}].{name}");
        if !d.t_start.is_finite() || d.t_end.is_nan() || d.t_end <= d.t_start {
            return Err(Invalid::new(k("t_end"), "t_start < t_end violated"));
        }
        finite3(&k("force"), &d.force)?;
        finite3(&k("torque"), &d.torque)?;
    }
    Ok(())
}

fn hil(hil: &HilSpec) -> Result<(), Invalid> {
    for (key, id) in [
        ("hil.system_id", hil.system_id),
        ("hil.peer_system_id", hil.peer_system_id),
    ] {
        if id == 0 {
            return Err(Invalid::new(key, "must be 1..=255 (0 is broadcast)"));
        }
    }
    positive("hil.link_timeout_ms", hil.link_timeout_ms)?;
    non_negative("hil.give_up_ms", hil.give_up_ms)?;
    positive("hil.connect_timeout_s", hil.connect_timeout_s)?;
    let [lat, lon, alt] = hil.home;
    if !(lat.abs() < 90.0 && lon.abs() <= 180.0 && alt.is_finite()) {
        return Err(Invalid::new(
            "hil.home",
            format!(
                "must be [lat deg in (-90, 90), lon deg in [-180, 180], alt m], got {:?}",
                hil.home
            ),
        ));
    }
    Ok(())
}

/// Wall-clock budgets become `Duration`s and deadlines (`Instant + Duration`), which panic on
/// overflow: bounded (fuzzing found 1e300 ms passing `positive`). `zero_ok` allows 0.
fn wall_ms(key: &str, v: f64, zero_ok: bool) -> Result<(), Invalid> {
    if v.is_finite() && (v > 0.0 || zero_ok && v == 0.0) && v <= MAX_WALL_BUDGET_MS {
        Ok(())
    } else {
        Err(Invalid::new(
            key,
            format!(
                "must be {} and at most {MAX_WALL_BUDGET_MS} (one hour), got {v}",
                if zero_ok { "non-negative" } else { "positive" }
            ),
        ))
    }
}

fn failsafe(fs: &FailsafeSpec) -> Result<(), Invalid> {
    positive("failsafe.setpoint_budget_ms", fs.setpoint_budget_ms)?;
    non_negative("failsafe.hold_s", fs.hold_s)?;
    positive("failsafe.descent_speed", fs.descent_speed)?;
    wall_ms("failsafe.state_budget_ms", fs.state_budget_ms, false)?;
    positive("failsafe.field_budget_ms", fs.field_budget_ms)?;
    positive("failsafe.command_budget_ms", fs.command_budget_ms)?;
    wall_ms("failsafe.lockstep_wait_ms", fs.lockstep_wait_ms, false)?;
    wall_ms("failsafe.restart_delay_ms", fs.restart_delay_ms, true)?;
    wall_ms("failsafe.hang_ms", fs.hang_ms, false)
}

fn initial(init: &InitialSpec) -> Result<(), Invalid> {
    finite3("initial.position", &init.position)?;
    finite3("initial.velocity", &init.velocity)?;
    finite3("initial.omega_world", &init.omega_world)?;
    let qn = init.orientation.iter().map(|x| x * x).sum::<f64>().sqrt();
    if qn.is_nan() || (qn - 1.0).abs() >= 1e-6 {
        return Err(Invalid::new(
            "initial.orientation",
            format!("must be a unit quaternion [w, x, y, z], norm is {qn}"),
        ));
    }
    Ok(())
}
