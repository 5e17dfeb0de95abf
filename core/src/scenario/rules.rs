//! The rules a scenario's values must keep beyond their types (signs, orderings, definiteness,
//! expressions), checked table by table in file order; the curve, the obstacles and the vehicle
//! are built on the way, once, so that what cannot be built is an error naming its key.

use super::Invalid;
use crate::curve::{check_expression, Curve};
use crate::obstacle::{Obstacle, ObstacleSet};
use crate::rotors::{RotorModel, MAX_ROTORS};
use crate::spec::{
    ActuatorOutput, ControlSpec, CurveSpec, DisturbanceSpec, FailsafeSpec, FieldSpec, GainsSpec,
    GcsSpec, HilSpec, Home, InitialSpec, InputMode, ObstacleSpec, PlantRotorSpec, PlantSpec,
    RatesSpec, RotorSpec, ScenarioSpec, ShapeSpec, TurbulenceLevel, Vec3Spec, VehicleSpec, YawSpec,
};
use crate::vehicle::{inertia_matrix, Vehicle};

/// Most samples of the global closest-point search: every guidance step may sample them all, so
/// beyond this a step takes milliseconds (and an absurd count, found by fuzzing, hung the
/// curve's construction).
pub const MAX_CURVE_SAMPLES: usize = 100_000;
/// Most RK4 sub-steps per plant step (each plant step runs them all, 1000 times a second).
pub const MAX_PLANT_SUBSTEPS: u32 = 1000;

/// Largest wall-clock budget, timeout or delay in any table, ms (one hour).
pub const MAX_WALL_BUDGET_MS: f64 = 3.6e6;
/// Smallest wall-clock wait (a timeout, a watchdog's budget), ms: a shorter one expires before a
/// wake-up of another process can arrive, and a process that waits it every step floods the
/// terminal with what it did not get.
pub const MIN_WALL_WAIT_MS: f64 = 1.0;
/// Smallest `failsafe.hang_ms`: heartbeats come every 10 ms, and a loaded machine delays some
/// by tens of ms; below this every process would be named hung.
pub const MIN_HANG_MS: f64 = 100.0;
/// Largest magnitude of any other number in a scenario (SI units: m, m/s, kg, N, s ...). Past
/// it no quadcopter flight is described, and products of such values overflow to infinity.
pub const MAX_MAGNITUDE: f64 = 1e9;
/// Largest controller or field gain.
pub const MAX_GAIN: f64 = 1e6;
/// Plant rates, Hz: below the floor a plant step is longer than any of the loops it feeds
/// waits for it; above the ceiling a second of flight is over 100 000 steps.
pub const MIN_PLANT_HZ: f64 = 1.0;
/// Plant rate ceiling, Hz (see [`MIN_PLANT_HZ`]).
pub const MAX_PLANT_HZ: f64 = 1e5;
/// Most plant steps in a run (`duration * plant_hz`): 116 days at 1 kHz.
pub const MAX_PLANT_STEPS: f64 = 1e10;
/// Longest `description`, characters (it is the figures' title and stands in reports).
pub const MAX_DESCRIPTION_CHARS: usize = 2000;
/// Largest finite-difference step of the field's Jacobian, m and s.
pub const MAX_JACOBIAN_STEP: f64 = 1.0;

/// What the checks built.
pub(super) struct Parts {
    pub curve: Curve,
    pub obstacles: ObstacleSet,
    pub vehicle: Vehicle,
    /// The plant's airframe (`[plant]` over `[vehicle]`).
    pub plant: Vehicle,
}

/// Checks every rule; the first one broken is the error. Builds the curve, the obstacles and
/// the vehicle.
pub(super) fn check(sc: &ScenarioSpec) -> Result<Parts, Invalid> {
    description(&sc.description)?;
    positive("duration", sc.duration)?;
    let vehicle = vehicle(&sc.vehicle)?;
    let plant = plant(sc)?;
    let curve = curve(&sc.curve)?;
    tunable(&sc.field, &sc.gains, &sc.control)?;
    rates(&sc.rates)?;
    duration(sc.duration, &sc.rates)?;
    let obstacles = obstacles(&sc.obstacles)?;
    for (i, f) in sc.faults.iter().enumerate() {
        f.check()
            .and_then(|()| fault_interval(f))
            .map_err(|(key, message)| Invalid::new(format!("fault[{i}].{key}"), message))?;
    }
    disturbances(&sc.disturbances, &sc.rates)?;
    wind(sc)?;
    sensors(sc)?;
    flight(sc)?;
    deadlines(&sc.deadlines)?;
    hil(&sc.hil)?;
    hil_estimator(sc)?;
    gcs(&sc.gcs)?;
    if let (ActuatorOutput::Px4Normalized, Some(r)) = (sc.hil.actuator_output, &sc.vehicle.rotors) {
        if r.force_min < 0.0 {
            return Err(Invalid::new(
                "hil.actuator_output",
                format!(
                    "px4_normalized motor commands are in [0, 1]: no reverse thrust, but \
                     vehicle.rotors.force_min = {:?} N",
                    r.force_min
                ),
            ));
        }
    }
    home(&sc.home)?;
    failsafe(&sc.failsafe)?;
    initial(&sc.initial)?;
    Ok(Parts {
        curve,
        obstacles,
        vehicle,
        plant,
    })
}

fn description(text: &str) -> Result<(), Invalid> {
    let n = text.chars().count();
    if n <= MAX_DESCRIPTION_CHARS {
        Ok(())
    } else {
        Err(Invalid::new(
            "description",
            format!(
                "{n} characters, at most {MAX_DESCRIPTION_CHARS}: it titles the figures \
                 (put longer notes in a TOML comment)"
            ),
        ))
    }
}

/// The run's length against its plant rate: at least one plant step, at most
/// [`MAX_PLANT_STEPS`]. Also checked when a command line overrides the duration.
pub(super) fn duration(duration: f64, rates: &RatesSpec) -> Result<(), Invalid> {
    positive("duration", duration)?;
    let steps = (duration * rates.plant_hz).round();
    if steps < 1.0 {
        return Err(Invalid::new(
            "duration",
            format!(
                "{duration:?} s at rates.plant_hz = {:?} Hz is no plant step: the run would \
                 log nothing",
                rates.plant_hz
            ),
        ));
    }
    if steps > MAX_PLANT_STEPS {
        return Err(Invalid::new(
            "duration",
            format!(
                "{duration:?} s at rates.plant_hz = {:?} Hz is {steps:e} plant steps, at \
                 most {MAX_PLANT_STEPS:e}",
                rates.plant_hz
            ),
        ));
    }
    Ok(())
}

/// Finite, positive and at most `max`.
fn positive_at_most(key: &str, v: f64, max: f64) -> Result<(), Invalid> {
    match v {
        v if v.is_finite() && v > 0.0 && v <= max => Ok(()),
        v if v.is_finite() && v > max => Err(too_large(key, v, max)),
        v => Err(Invalid::new(
            key,
            format!("must be positive and finite, got {v:?}"),
        )),
    }
}

fn non_negative_at_most(key: &str, v: f64, max: f64) -> Result<(), Invalid> {
    match v {
        v if v.is_finite() && v >= 0.0 && v <= max => Ok(()),
        v if v.is_finite() && v > max => Err(too_large(key, v, max)),
        v => Err(Invalid::new(
            key,
            format!("must be non-negative and finite, got {v:?}"),
        )),
    }
}

fn too_large(key: &str, v: f64, max: f64) -> Invalid {
    Invalid::new(key, format!("must be at most {max:e}, got {v:?}"))
}

fn positive(key: &str, v: f64) -> Result<(), Invalid> {
    positive_at_most(key, v, MAX_MAGNITUDE)
}

fn non_negative(key: &str, v: f64) -> Result<(), Invalid> {
    non_negative_at_most(key, v, MAX_MAGNITUDE)
}

/// Finite and within `[-MAX_MAGNITUDE, MAX_MAGNITUDE]`.
fn finite(key: &str, v: f64) -> Result<(), Invalid> {
    if v.is_finite() && v.abs() <= MAX_MAGNITUDE {
        Ok(())
    } else {
        Err(Invalid::new(
            key,
            format!("must be finite (within ±{MAX_MAGNITUDE:e}), got {v:?}"),
        ))
    }
}

fn finite3(key: &str, v: &Vec3Spec) -> Result<(), Invalid> {
    if v.iter().all(|x| x.is_finite() && x.abs() <= MAX_MAGNITUDE) {
        Ok(())
    } else {
        Err(Invalid::new(
            key,
            format!("must be finite (within ±{MAX_MAGNITUDE:e}), got {v:?}"),
        ))
    }
}

fn vehicle(veh: &VehicleSpec) -> Result<Vehicle, Invalid> {
    airframe("vehicle", veh)
}

/// An airframe under `[vehicle]`'s rules, its keys named under `table` (`vehicle`, `plant`).
fn airframe(table: &str, veh: &VehicleSpec) -> Result<Vehicle, Invalid> {
    let key = |name: &str| format!("{table}.{name}");
    positive(&key("mass"), veh.mass)?;
    positive("vehicle.g", veh.g)?;
    positive(&key("rate_time_constant"), veh.rate_time_constant)?;
    finite3(&key("inertia"), &veh.inertia)?;
    finite3(&key("inertia_products"), &veh.inertia_products)?;
    if inertia_matrix(veh.inertia, veh.inertia_products)
        .cholesky()
        .is_none()
    {
        return Err(Invalid::new(
            key("inertia"),
            "inertia is not positive definite",
        ));
    }
    if let Some(r) = &veh.rotors {
        rotors(&key("rotors"), r)?;
    }
    Ok(Vehicle::from_spec(veh))
}

/// `[vehicle.rotors]` (or `[plant.rotors]`, `table`): a preset with its arm and moment, or
/// explicit rotors (not both); the limits and the lag; and a geometry that commands thrust,
/// roll, pitch and yaw independently.
fn rotors(table: &str, r: &RotorSpec) -> Result<(), Invalid> {
    let key = |name: &str| format!("{table}.{name}");
    if r.rotors.is_empty() {
        for (name, value) in [
            ("arm_length", r.arm_length),
            ("yaw_moment_per_force", r.yaw_moment_per_force),
        ] {
            let v = value.ok_or_else(|| {
                Invalid::new(
                    key(name),
                    format!(
                        "missing: a preset (`quad_plus` when `preset` is absent) needs \
                         `arm_length` and `yaw_moment_per_force`; or give [[{table}.rotor]] tables"
                    ),
                )
            })?;
            positive(&key(name), v)?;
        }
    } else {
        rotor_tables(table, r)?;
    }
    non_negative(&key("time_constant"), r.time_constant)?;
    finite(&key("force_min"), r.force_min)?;
    finite(&key("force_max"), r.force_max)?;
    if r.force_min >= r.force_max {
        return Err(Invalid::new(
            key("force_max"),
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
                table.to_string()
            } else {
                key("rotor")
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

/// `[[vehicle.rotors.rotor]]` tables (under `table`): 4 to [`MAX_ROTORS`] of them, instead of a
/// preset, each with a finite position and km and a non-zero finite axis.
fn rotor_tables(table: &str, r: &RotorSpec) -> Result<(), Invalid> {
    for (name, given) in [
        ("preset", r.preset.is_some()),
        ("arm_length", r.arm_length.is_some()),
        ("yaw_moment_per_force", r.yaw_moment_per_force.is_some()),
    ] {
        if given {
            return Err(Invalid::new(
                format!("{table}.{name}"),
                format!(
                    "not with [[{table}.rotor]] tables, which give each rotor's position and km"
                ),
            ));
        }
    }
    if !(4..=MAX_ROTORS).contains(&r.rotors.len()) {
        return Err(Invalid::new(
            format!("{table}.rotor"),
            format!(
                "{} rotor tables: 4 to {MAX_ROTORS} are supported",
                r.rotors.len()
            ),
        ));
    }
    for (i, rotor) in r.rotors.iter().enumerate() {
        let key = |name: &str| format!("{table}.rotor[{i}].{name}");
        finite3(&key("position_frd"), &rotor.position_frd)?;
        finite3(&key("axis_frd"), &rotor.axis_frd)?;
        let norm = rotor.axis_frd.iter().map(|a| a * a).sum::<f64>().sqrt();
        if !(norm > 1e-9 && norm.is_finite()) {
            return Err(Invalid::new(
                key("axis_frd"),
                format!("must be a direction, got {:?}", rotor.axis_frd),
            ));
        }
        finite(&key("km"), rotor.km)?;
    }
    Ok(())
}

/// `[plant]` over `[vehicle]`, key by key: the plant's airframe spec.
pub(crate) fn plant_vehicle(
    plant: &PlantSpec,
    belief: &VehicleSpec,
) -> Result<VehicleSpec, Invalid> {
    let rotors = match (&plant.rotors, &belief.rotors) {
        (None, r) => r.clone(),
        (Some(p), r) => Some(plant_rotors(p, r.as_ref())?),
    };
    Ok(VehicleSpec {
        mass: plant.mass.unwrap_or(belief.mass),
        inertia: plant.inertia.unwrap_or(belief.inertia),
        inertia_products: plant.inertia_products.unwrap_or(belief.inertia_products),
        g: belief.g,
        rotors,
        rate_time_constant: plant
            .rate_time_constant
            .unwrap_or(belief.rate_time_constant),
    })
}

/// `[plant.rotors]` over `[vehicle.rotors]` (if any): limits and lag key by key, the geometry
/// whole from the side that gives one (rotor tables, or a preset's keys).
fn plant_rotors(p: &PlantRotorSpec, belief: Option<&RotorSpec>) -> Result<RotorSpec, Invalid> {
    let base = belief.cloned().unwrap_or_default();
    let preset_given =
        p.preset.is_some() || p.arm_length.is_some() || p.yaw_moment_per_force.is_some();
    let (preset, arm_length, yaw_moment_per_force, rotors) = if !p.rotors.is_empty() {
        (
            p.preset,
            p.arm_length,
            p.yaw_moment_per_force,
            p.rotors.clone(),
        )
    } else if preset_given {
        let from_tables = !base.rotors.is_empty();
        let inherit = |v: Option<f64>, b: Option<f64>| v.or(if from_tables { None } else { b });
        (
            p.preset.or(if from_tables { None } else { base.preset }),
            inherit(p.arm_length, base.arm_length),
            inherit(p.yaw_moment_per_force, base.yaw_moment_per_force),
            Vec::new(),
        )
    } else {
        (
            base.preset,
            base.arm_length,
            base.yaw_moment_per_force,
            base.rotors.clone(),
        )
    };
    let force_max = match (p.force_max, belief) {
        (Some(f), _) => f,
        (None, Some(b)) => b.force_max,
        (None, None) => {
            return Err(Invalid::new(
                "plant.rotors.force_max",
                "missing: [vehicle] has no rotors to take it from",
            ))
        }
    };
    Ok(RotorSpec {
        preset,
        arm_length,
        yaw_moment_per_force,
        rotors,
        force_min: p.force_min.unwrap_or(base.force_min),
        force_max,
        time_constant: p.time_constant.unwrap_or(base.time_constant),
    })
}

/// `[plant]`: the plant's airframe under `[vehicle]`'s rules (keys named `plant.*`), a drag
/// that is finite and non-negative, and a finite ground not above the start.
fn plant(sc: &ScenarioSpec) -> Result<Vehicle, Invalid> {
    let spec = plant_vehicle(&sc.plant, &sc.vehicle)?;
    let built = airframe("plant", &spec)?;
    if sc
        .plant
        .drag
        .iter()
        .any(|d| !(d.is_finite() && *d >= 0.0 && *d <= MAX_MAGNITUDE))
    {
        return Err(Invalid::new(
            "plant.drag",
            format!(
                "must be non-negative and finite per axis, N/(m/s), got {:?}",
                sc.plant.drag
            ),
        ));
    }
    if let Some(height) = sc.plant.ground_m {
        finite("plant.ground_m", height)?;
        if sc.initial.position[2] < height {
            return Err(Invalid::new(
                "plant.ground_m",
                format!(
                    "the start (initial.position z = {}) is below the ground ({height} m)",
                    sc.initial.position[2]
                ),
            ));
        }
    }
    Ok(built)
}

/// `[wind]`: finite mean, non-negative intensities (a preset or `sigma`, not both), positive
/// scale lengths and speed, an altitude in the low-altitude model's range; and a drag for it to
/// act through.
fn wind(sc: &ScenarioSpec) -> Result<(), Invalid> {
    let Some(w) = &sc.wind else {
        return Ok(());
    };
    finite3("wind.mean", &w.mean)?;
    if let Some(sigma) = &w.sigma {
        if w.turbulence != TurbulenceLevel::None {
            return Err(Invalid::new(
                "wind.sigma",
                "not with `turbulence`: give the intensities one way",
            ));
        }
        for s in sigma {
            non_negative("wind.sigma", *s).map_err(|_| {
                Invalid::new(
                    "wind.sigma",
                    format!("must be non-negative and finite, m/s, got {sigma:?}"),
                )
            })?;
        }
    }
    if let Some(l) = &w.scale_length {
        for v in l {
            positive("wind.scale_length", *v).map_err(|_| {
                Invalid::new(
                    "wind.scale_length",
                    format!("must be positive and finite, m, got {l:?}"),
                )
            })?;
        }
    }
    if let Some(h) = w.altitude {
        let (lo, hi) = crate::wind::LOW_ALTITUDE_M;
        if !(lo..=hi).contains(&h) {
            return Err(Invalid::new(
                "wind.altitude",
                format!(
                    "must be within the low-altitude model's {lo:.3} to {hi:.1} m (10 to 1000 \
                     ft), got {h:?}"
                ),
            ));
        }
    }
    if let Some(v) = w.speed {
        positive("wind.speed", v)?;
    }
    let blows = w.mean.iter().any(|v| *v != 0.0)
        || w.turbulence != TurbulenceLevel::None
        || w.sigma.is_some_and(|s| s.iter().any(|v| *v > 0.0));
    if blows && sc.plant.drag.iter().all(|d| *d == 0.0) {
        return Err(Invalid::new(
            "wind",
            "blows, but `plant.drag` is zero and the wind acts on the vehicle only through \
             its drag: set `plant.drag` (N/(m/s) per body axis)",
        ));
    }
    Ok(())
}

fn curve(c: &CurveSpec) -> Result<Curve, Invalid> {
    finite("curve.s_min", c.s_min)?;
    finite("curve.s_max", c.s_max)?;
    if c.s_min >= c.s_max {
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
    built_curve(c).map_err(|m| {
        let key = ["x", "y", "z"]
            .into_iter()
            .find(|n| m.starts_with(&format!("curve {n} ")))
            .map_or("curve".to_string(), |n| format!("curve.{n}"));
        Invalid::new(key, m)
    })
}

thread_local! {
    /// The last curve built on this thread, with its spec.
    static LAST_CURVE: std::cell::RefCell<Option<(CurveSpec, Curve)>> =
        const { std::cell::RefCell::new(None) };
}

/// [`Curve::from_spec`], kept for the next call with the same spec: building a curve compiles
/// and checks its expressions (3 M instructions for the paper's), which a sweep of thousands of
/// flights of one curve would do for each. The result is a function of the spec alone.
fn built_curve(c: &CurveSpec) -> Result<Curve, String> {
    let cached = LAST_CURVE.with_borrow(|last| {
        last.as_ref()
            .filter(|(spec, _)| spec == c)
            .map(|(_, curve)| curve.clone())
    });
    if let Some(curve) = cached {
        return Ok(curve);
    }
    let curve = Curve::from_spec(c)?;
    LAST_CURVE.set(Some((c.clone(), curve.clone())));
    Ok(curve)
}

/// The tables a live change may touch (`crate::tuning`).
pub(super) fn tunable(f: &FieldSpec, g: &GainsSpec, c: &ControlSpec) -> Result<(), Invalid> {
    field(f)?;
    gains(g, c.mode)?;
    control(c)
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
    positive("field.d_in0", f.d_in0)?;
    if let Some(k) = f.k_g_obstacle {
        positive_at_most("field.k_g_obstacle", k, MAX_GAIN)?;
    }
    positive_at_most(
        "field.jacobian_step_p",
        f.jacobian_step_p,
        MAX_JACOBIAN_STEP,
    )?;
    positive_at_most(
        "field.jacobian_step_t",
        f.jacobian_step_t,
        MAX_JACOBIAN_STEP,
    )?;
    positive("field.max_field_rate", f.max_field_rate)
}

/// Every gain at most [`MAX_GAIN`] (found trying the stack: `k_w = 1e300` flew NaN rows).
fn gains(g: &GainsSpec, mode: InputMode) -> Result<(), Invalid> {
    positive("gains.v_r", g.v_r)?;
    positive_at_most("gains.k_g", g.k_g, MAX_GAIN)?;
    non_negative_at_most("gains.k_p", g.k_p, MAX_GAIN)?;
    non_negative_at_most("gains.k_vi", g.k_vi, MAX_GAIN)?;
    positive_at_most("gains.k_v", g.k_v, MAX_GAIN)?;
    positive_at_most("gains.k_o", g.k_o, MAX_GAIN)?;
    non_negative_at_most("gains.k_wi", g.k_wi, MAX_GAIN)?;
    if mode == InputMode::Torque {
        positive_at_most("gains.k_w", g.k_w, MAX_GAIN)
    } else {
        non_negative_at_most("gains.k_w", g.k_w, MAX_GAIN)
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
    // `inf` (the default) is no limit.
    if ctl.max_thrust != f64::INFINITY {
        positive("control.max_thrust", ctl.max_thrust)?;
    }
    if let YawSpec::Fixed { psi_d } = ctl.yaw {
        finite("control.yaw.psi_d", psi_d)?;
    }
    Ok(())
}

fn rates(r: &RatesSpec) -> Result<(), Invalid> {
    // Found trying the stack: 0.001 Hz gave a run of no step and an empty log, exit 0; 1e9 Hz
    // asked for 456 GB of log rows.
    if !(r.plant_hz.is_finite() && (MIN_PLANT_HZ..=MAX_PLANT_HZ).contains(&r.plant_hz)) {
        return Err(Invalid::new(
            "rates.plant_hz",
            format!(
                "must be in [{MIN_PLANT_HZ}, {MAX_PLANT_HZ:e}] Hz, got {:?}",
                r.plant_hz
            ),
        ));
    }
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
        finite3(&k("angular_velocity"), &o.angular_velocity)?;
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
            for p in points {
                finite3(&k("shape.points"), p)?;
            }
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
            for v in vertices {
                finite3(&k("shape.vertices"), v)?;
            }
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

fn disturbances(specs: &[DisturbanceSpec], rates: &RatesSpec) -> Result<(), Invalid> {
    for (i, d) in specs.iter().enumerate() {
        let k = |name: &str| format!("disturbance[{i}].{name}");
        finite(&k("t_start"), d.t_start)?;
        // `inf` (the default) lasts to the end of the run.
        if d.t_end != f64::INFINITY {
            finite(&k("t_end"), d.t_end)?;
        }
        if d.t_end <= d.t_start {
            return Err(Invalid::new(k("t_end"), "t_start < t_end violated"));
        }
        finite3(&k("force"), &d.force)?;
        finite3(&k("torque"), &d.torque)?;
        if let Some(sine) = &d.sine {
            // The plant holds a disturbance over each step: past half its rate a sine aliases.
            let nyquist = 0.5 * rates.plant_hz;
            positive_at_most(&k("sine.frequency_hz"), sine.frequency_hz, nyquist).map_err(|e| {
                Invalid::new(
                    e.key,
                    format!(
                        "{} (at most half of rates.plant_hz = {:?} Hz: the plant holds \
                             the disturbance over each step)",
                        e.message, rates.plant_hz
                    ),
                )
            })?;
            finite(&k("sine.phase"), sine.phase)?;
        }
    }
    Ok(())
}

fn gcs(gcs: &GcsSpec) -> Result<(), Invalid> {
    if gcs.system_id == 0 {
        return Err(Invalid::new(
            "gcs.system_id",
            "must be 1..=255 (0 is broadcast)",
        ));
    }
    if gcs
        .signing_key
        .as_ref()
        .is_some_and(|p| p.as_os_str().is_empty())
    {
        return Err(Invalid::new(
            "gcs.signing_key",
            "is empty (leave it out for no signing)",
        ));
    }
    // At most a million a second: far beyond what one socket delivers, and a token bucket of
    // that size stays exact in f64.
    positive_at_most("gcs.changes_per_s", gcs.changes_per_s, 1e6)?;
    positive_at_most("gcs.changes_burst", gcs.changes_burst, 1e6)?;
    positive_at_most("gcs.datagrams_per_s", gcs.datagrams_per_s, 1e6)?;
    if gcs.changes_burst < 1.0 {
        return Err(Invalid::new(
            "gcs.changes_burst",
            format!("must be at least 1 (one change), got {}", gcs.changes_burst),
        ));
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
    // Found trying the stack: 1e300 passed `positive` and panicked in `igc-hil`.
    wall("hil.link_timeout_ms", hil.link_timeout_ms, Wall::WAIT_MS)?;
    wall("hil.give_up_ms", hil.give_up_ms, Wall::DELAY_MS)?;
    wall("hil.connect_timeout_s", hil.connect_timeout_s, Wall::WAIT_S)?;
    if let Some(h @ [lat, lon, alt]) = hil.home {
        if !geodetic_ok(lat, lon, alt) {
            return Err(Invalid::new(
                "hil.home",
                format!("must be [lat deg in (-90, 90), lon deg in [-180, 180], alt m], got {h:?}"),
            ));
        }
    }
    let fac = hil.thrust_model_factor;
    if !(0.0..=1.0).contains(&fac) {
        return Err(Invalid::new(
            "hil.thrust_model_factor",
            format!(
                "PX4's THR_MDL_FAC must be in [0, 1] (0 thrust linear in the command, 1 \
                 quadratic), got {fac}"
            ),
        ));
    }
    let jerk = hil.filter_jerk_psd;
    if !(jerk.is_finite() && jerk > 0.0 && jerk <= MAX_MAGNITUDE) {
        return Err(Invalid::new(
            "hil.filter_jerk_psd",
            format!("must be positive and at most {MAX_MAGNITUDE:e}, got {jerk}"),
        ));
    }
    let stds = hil.filter_position_std_m.unwrap_or([1.0; 3]);
    for (key, v) in stds
        .iter()
        .map(|v| ("hil.filter_position_std_m", *v))
        .chain([
            ("hil.filter_velocity_std_m_s", hil.filter_velocity_std_m_s),
            ("hil.filter_accel_std_m_s2", hil.filter_accel_std_m_s2),
        ])
    {
        // A zero would make the filter's innovation covariance singular.
        if !(1e-9..=MAX_MAGNITUDE).contains(&v) {
            return Err(Invalid::new(
                key,
                format!("must be in [1e-9, {MAX_MAGNITUDE:e}] (m, m/s, m/s^2), got {v}"),
            ));
        }
    }
    Ok(())
}

/// `hil.state_filter = "estimator"` flies on the estimator: it needs `[sensors]`, what it
/// believes of the peer's sensors (whose own rule asks for a position source).
fn hil_estimator(sc: &ScenarioSpec) -> Result<(), Invalid> {
    let estimator = sc.hil.state_filter == crate::spec::StateFilterKind::Estimator;
    if estimator && sc.sensors.is_none() {
        return Err(Invalid::new(
            "hil.state_filter",
            "\"estimator\" needs [sensors]: what it believes of the peer's sensors, with a \
             position source, [sensors.mocap] (the peer's state message as a pose) or \
             [sensors.gnss] (HIL_GPS)",
        ));
    }
    if sc.hil.state_is_truth && !estimator {
        return Err(Invalid::new(
            "hil.state_is_truth",
            "needs hil.state_filter = \"estimator\": without it the peer's state is what the \
             set flies on, not a truth beside an estimate",
        ));
    }
    Ok(())
}

/// A latitude off the poles (the flat-earth conversion divides by `cos(lat)`), a longitude, and
/// a finite altitude of at most [`MAX_MAGNITUDE`] m.
fn geodetic_ok(lat: f64, lon: f64, alt: f64) -> bool {
    lat.abs() < 90.0 && lon.abs() <= 180.0 && alt.is_finite() && alt.abs() <= MAX_MAGNITUDE
}

/// Largest `|home.alt_m|`, m: far above anything that flies, far within the `i32` millimetres
/// of MAVLink's altitudes.
pub const MAX_HOME_ALT_M: f64 = 1e5;

fn home(h: &Home) -> Result<(), Invalid> {
    if h.lat_deg.is_nan() || h.lat_deg.abs() >= 90.0 {
        return Err(Invalid::new(
            "home.lat_deg",
            format!("must be in (-90, 90) deg, got {}", h.lat_deg),
        ));
    }
    if h.lon_deg.is_nan() || h.lon_deg.abs() > 180.0 {
        return Err(Invalid::new(
            "home.lon_deg",
            format!("must be in [-180, 180] deg, got {}", h.lon_deg),
        ));
    }
    if !(h.alt_m.is_finite() && h.alt_m.abs() <= MAX_HOME_ALT_M) {
        return Err(Invalid::new(
            "home.alt_m",
            format!(
                "must be finite, |alt| <= {MAX_HOME_ALT_M} m (above mean sea level), got {}",
                h.alt_m
            ),
        ));
    }
    Ok(())
}

/// The bounds of one wall-clock value and the unit it is written in. Every such value becomes a
/// `Duration` and deadlines (`Instant + Duration`), which panic on overflow (fuzzing found
/// 1e300 ms passing `positive`): all are at most [`MAX_WALL_BUDGET_MS`], the waits at least
/// `min_ms`.
#[derive(Clone, Copy)]
struct Wall {
    /// The unit's length, ms.
    unit_ms: f64,
    unit: &'static str,
    /// Smallest value, ms; 0 allows 0.
    min_ms: f64,
}

impl Wall {
    /// A timeout or watchdog budget in ms.
    const WAIT_MS: Wall = Wall {
        unit_ms: 1.0,
        unit: "ms",
        min_ms: MIN_WALL_WAIT_MS,
    };
    /// A timeout in s.
    const WAIT_S: Wall = Wall {
        unit_ms: 1e3,
        unit: "s",
        min_ms: MIN_WALL_WAIT_MS,
    };
    /// A delay or grace period in ms: 0 is none.
    const DELAY_MS: Wall = Wall {
        unit_ms: 1.0,
        unit: "ms",
        min_ms: 0.0,
    };
    /// A latency budget misses are counted against, in ms or us: any positive value.
    const BUDGET_MS: Wall = Wall {
        unit_ms: 1.0,
        unit: "ms",
        min_ms: f64::MIN_POSITIVE,
    };
    const BUDGET_US: Wall = Wall {
        unit_ms: 1e-3,
        unit: "us",
        min_ms: f64::MIN_POSITIVE,
    };

    fn at_least(self, min_ms: f64) -> Wall {
        Wall { min_ms, ..self }
    }
}

fn wall(key: &str, v: f64, w: Wall) -> Result<(), Invalid> {
    let (min, max) = (w.min_ms / w.unit_ms, MAX_WALL_BUDGET_MS / w.unit_ms);
    if v.is_finite() && v >= min && v <= max && (v > 0.0 || w.min_ms == 0.0) {
        return Ok(());
    }
    let lower = if w.min_ms == 0.0 {
        "non-negative".to_string()
    } else if w.min_ms == f64::MIN_POSITIVE {
        "positive".to_string()
    } else {
        format!("at least {min} {}", w.unit)
    };
    Err(Invalid::new(
        key,
        format!(
            "must be {lower} and at most {max} {} (one hour), got {v:?}",
            w.unit
        ),
    ))
}

fn deadlines(d: &crate::spec::DeadlineSpec) -> Result<(), Invalid> {
    wall("deadlines.inner_us", d.inner_us, Wall::BUDGET_US)?;
    wall("deadlines.outer_ms", d.outer_ms, Wall::BUDGET_MS)
}

fn failsafe(fs: &FailsafeSpec) -> Result<(), Invalid> {
    // Plant-time budgets: as long as a run may be, but finite.
    for (key, v) in [
        ("failsafe.setpoint_budget_ms", fs.setpoint_budget_ms),
        ("failsafe.field_budget_ms", fs.field_budget_ms),
        ("failsafe.command_budget_ms", fs.command_budget_ms),
    ] {
        positive(key, v)?;
    }
    non_negative("failsafe.hold_s", fs.hold_s)?;
    positive("failsafe.descent_speed", fs.descent_speed)?;
    positive("failsafe.geofence_m", fs.geofence_m)?;
    non_negative("failsafe.geofence_s", fs.geofence_s)?;
    finite("failsafe.floor_m", fs.floor_m)?;
    positive_at_most("failsafe.tilt_limit_deg", fs.tilt_limit_deg, 180.0)?;
    positive("failsafe.speed_limit", fs.speed_limit)?;
    non_negative("failsafe.limit_s", fs.limit_s)?;
    wall(
        "failsafe.state_budget_ms",
        fs.state_budget_ms,
        Wall::WAIT_MS,
    )?;
    // Found trying the stack: 1e-300 ms declared every producer lost and back on every state,
    // 566 000 lines in 2 s.
    wall(
        "failsafe.lockstep_wait_ms",
        fs.lockstep_wait_ms,
        Wall::WAIT_MS,
    )?;
    wall(
        "failsafe.restart_delay_ms",
        fs.restart_delay_ms,
        Wall::DELAY_MS,
    )?;
    wall(
        "failsafe.hang_ms",
        fs.hang_ms,
        Wall::WAIT_MS.at_least(MIN_HANG_MS),
    )
}

/// A freeze stalls a real-time process on the wall clock for its whole interval: bounded like
/// the wall budgets.
fn fault_interval(f: &crate::fault::FaultSpec) -> Result<(), (&'static str, String)> {
    let max_s = MAX_WALL_BUDGET_MS * 1e-3;
    match f.t_end {
        Some(end) if f.kind == crate::fault::FaultKind::Freeze && end - f.t_start > max_s => Err((
            "t_end",
            format!(
                "a freeze of {} s: at most {max_s} s (one hour)",
                end - f.t_start
            ),
        )),
        _ => Ok(()),
    }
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

/// The longest sensor delay, s: the estimator keeps this much history to fuse a late
/// measurement at its time (`crate::estimator`).
pub const MAX_SENSOR_DELAY_S: f64 = 0.5;

/// `[sensors]`: every rate positive and at most the plant's (a sensor samples on plant steps),
/// delays within the estimator's history, noises non-negative, a magnetic field that is not zero.
fn sensors(sc: &ScenarioSpec) -> Result<(), Invalid> {
    let Some(spec) = &sc.sensors else {
        return Ok(());
    };
    let p = crate::sensors::SensorParams::from_spec(spec);
    let plant_hz = sc.rates.plant_hz;
    let i = &p.imu;
    positive_at_most("sensors.imu.rate_hz", i.rate_hz, plant_hz)?;
    for (key, v) in [
        ("gyro_noise_density", i.gyro_noise_density),
        ("gyro_bias_sigma", i.gyro_bias_sigma),
        ("gyro_bias_random_walk", i.gyro_bias_random_walk),
        ("accel_noise_density", i.accel_noise_density),
        ("accel_bias_sigma", i.accel_bias_sigma),
        ("accel_bias_random_walk", i.accel_bias_random_walk),
    ] {
        non_negative(&format!("sensors.imu.{key}"), v)?;
    }
    if let Some(e) = &spec.estimator {
        for (key, v) in [
            ("accel_noise_density", e.accel_noise_density),
            ("gyro_noise_density", e.gyro_noise_density),
            ("mocap_position_sigma", e.mocap_position_sigma),
        ] {
            if let Some(v) = v {
                non_negative(&format!("sensors.estimator.{key}"), v)?;
            }
        }
        if e.mocap_position_sigma.is_some() && spec.mocap.is_none() {
            return Err(Invalid::new(
                "sensors.estimator.mocap_position_sigma",
                "needs [sensors.mocap]: there is no motion capture to believe",
            ));
        }
    }
    if let Some(g) = &p.gnss {
        positive_at_most("sensors.gnss.rate_hz", g.rate_hz, plant_hz)?;
        non_negative_at_most("sensors.gnss.delay_s", g.delay_s, MAX_SENSOR_DELAY_S)?;
        non_negative("sensors.gnss.horizontal_sigma", g.horizontal_sigma)?;
        non_negative("sensors.gnss.vertical_sigma", g.vertical_sigma)?;
        non_negative("sensors.gnss.velocity_sigma", g.velocity_sigma)?;
    }
    if let Some(m) = &p.mocap {
        positive_at_most("sensors.mocap.rate_hz", m.rate_hz, plant_hz)?;
        non_negative_at_most("sensors.mocap.delay_s", m.delay_s, MAX_SENSOR_DELAY_S)?;
        non_negative("sensors.mocap.position_sigma", m.position_sigma)?;
        non_negative("sensors.mocap.attitude_sigma", m.attitude_sigma)?;
    }
    if let Some(b) = &p.baro {
        positive_at_most("sensors.baro.rate_hz", b.rate_hz, plant_hz)?;
        non_negative("sensors.baro.sigma", b.sigma)?;
    }
    if let Some(m) = &p.mag {
        positive_at_most("sensors.mag.rate_hz", m.rate_hz, plant_hz)?;
        non_negative("sensors.mag.sigma", m.sigma)?;
        let field: Vec3Spec = m.field_world.into();
        finite3("sensors.mag.field_world", &field)?;
        if m.field_world.norm() == 0.0 {
            return Err(Invalid::new(
                "sensors.mag.field_world",
                "must not be zero: a magnetometer needs a field to point along",
            ));
        }
    }
    if p.gnss.is_none() && p.mocap.is_none() {
        return Err(Invalid::new(
            "sensors",
            "needs a position source: a [sensors.gnss] or a [sensors.mocap] table (an IMU \
             alone drifts without bound)",
        ));
    }
    Ok(())
}

/// Longest spool-up, s: PX4 disarms an armed vehicle that has not taken off within 10 s.
const MAX_SPOOL_S: f64 = 10.0;

/// `[flight]`: a ground to start from and land on, positive take-off figures, a landing within
/// the run; a ground start at rest on the ground.
fn flight(sc: &ScenarioSpec) -> Result<(), Invalid> {
    let Some(f) = &sc.flight else {
        return Ok(());
    };
    let Some(ground) = sc.plant.ground_m else {
        return Err(Invalid::new(
            "flight",
            "needs a ground to take off from and land on: set plant.ground_m".to_string(),
        ));
    };
    if ground < sc.failsafe.floor_m {
        return Err(Invalid::new(
            "plant.ground_m",
            format!(
                "{ground} m is below failsafe.floor_m = {} m: on the ground the flight would be \
                 declared lost (below-floor)",
                sc.failsafe.floor_m
            ),
        ));
    }
    positive("flight.takeoff_altitude_m", f.takeoff_altitude_m)?;
    positive("flight.climb_speed", f.climb_speed)?;
    positive_at_most("flight.yaw_rate_deg_s", f.yaw_rate_deg_s, 360.0)?;
    non_negative_at_most("flight.spool_s", f.spool_s, MAX_SPOOL_S)?;
    if let Some(at) = f.land_at {
        if !(at.is_finite() && (0.0..sc.duration).contains(&at)) {
            return Err(Invalid::new(
                "flight.land_at",
                format!(
                    "must be a plant time within the run [0, {}) s, got {at:?}",
                    sc.duration
                ),
            ));
        }
    }
    if let Some(v) = f.descent_speed {
        positive("flight.descent_speed", v)?;
    }
    if let Some(h) = f.return_altitude_m {
        positive("flight.return_altitude_m", h)?;
    }
    flight_command(Some(f))?;
    let start = &sc.initial;
    if f.start == crate::spec::FlightStart::Ground {
        if start.position[2] != ground {
            return Err(Invalid::new(
                "initial.position",
                format!(
                    "a ground start (flight.start = \"ground\") rests on the ground: z must be \
                     plant.ground_m = {ground} m, got {} m",
                    start.position[2]
                ),
            ));
        }
        if start.velocity != [0.0; 3] || start.omega_world != [0.0; 3] {
            return Err(Invalid::new(
                "initial.velocity",
                "a ground start is at rest: initial.velocity and initial.omega_world must be \
                 zero"
                    .to_string(),
            ));
        }
    }
    Ok(())
}

/// `flight.command` is a command's code, or a take-off's height (`crate::flight::Order`; a live
/// change must keep it so).
pub(super) fn flight_command(f: Option<&crate::spec::FlightSpec>) -> Result<(), Invalid> {
    match f {
        Some(f) => crate::flight::Order::from_value(f.command)
            .map(|_| ())
            .map_err(|message| Invalid::new("flight.command", message)),
        None => Ok(()),
    }
}
