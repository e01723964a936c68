//! Looks for a ball-in-cup demonstration that catches in the simulation AND
//! whose cup path the iiwa's safety gate passes at its defaults (50% of the
//! joint speed limits, 5 rad/s^2) at a given nominal posture.
//!
//! The cup path is a uniform cubic B-spline in x and z (a control point every
//! ~0.27 s, at rest at both ends) as in `psearch-tasks`' `ball_in_cup_demo`,
//! searched by a (1+1) evolution strategy on the simulator; the gate's peak
//! joint speed share and acceleration (the planner's IK at the servo period,
//! the gate's finite differences) are penalized above `V_SHARE` and `ACC`,
//! kept under the defaults so that the DMP's reproduction and explored
//! rollouts have some room. Prints the best found; writes OUT.csv (t, x, z,
//! starting at (0.5, 0.6) like the shipped demonstration).
//!
//! `... --example iiwa_design_demo -- --pump CONFIG [T_S] [A_MAX] [V_MAX] [L_M] [Q2 B]`:
//! the swing-up alone by energy pumping (see [`pump_path`]).
//!
//! `... -- --check CONFIG A1 .. A7 [SCALE]`: the gate's peaks per joint for
//! CONFIG's initial mean at another nominal posture (see [`check_mode`]).
//! `DESIGN_A1_DEG=90` turns the searched posture so that x is tangential
//! to A1.
//!
//! More environment variables of the search:
//! - `DESIGN_CUP_CAPS=V,A`: cap the cup's own peak speed (m/s) and
//!   acceleration (m/s^2) instead of the joints' (no IK): what the physics
//!   alone needs, whatever the arm.
//! - `DESIGN_VIRTUAL_ARM=1`: simulate the ball on the cup path the virtual
//!   arm executes (KST's saturating step behind the 40 ms lag, see
//!   [`executed`]), scored at rim contact as the virtual camera scores
//!   (`DESIGN_RIM_CONTACT=0`: at the literal rim crossing).
//! - `DESIGN_INIT=FILE`: start from the control points a search wrote
//!   (`OUT.csv.params`, written next to every OUT.csv).
//! - `DESIGN_ROBUST=0.97,1,1.03`: score the path scaled by each factor and
//!   average (a swing that still catches a little weaker or stronger).
//!
//! `cargo run --release -p psearch-adapters --features ball-in-cup-camera --example iiwa_design_demo -- CONFIG OUT.csv [T_S] [SEED] [ITERS] [Q2_DEG B_DEG] [V_SHARE ACC] [AMP0_M] [TARGET_D_MM] [KNOT_S] [PUMP_A PUMP_V]`
//!
//! CONFIG gives the tool offset and the task's other keys; the nominal
//! posture searched at is [0, Q2, 0, -B, 0, -(Q2 + B), 0] deg (the cup
//! upright), the path's (0, 0) at its tool point.
use psearch_adapters::iiwa::kinematics::joints_from_deg;
use psearch_adapters::iiwa::plan::{Geometry, JointPlan, check, plan};
use psearch_adapters::iiwa::{ExecutedMotion, IiwaSettings, IiwaTaskConfig, ServoStep, SimOptions};
use psearch_core::nalgebra::Vector3;
use psearch_core::{BuildOptions, Trajectory};
use psearch_tasks::ball_in_cup::{BallInCup, BallInCupConfig};

const DT: f64 = 0.01;
/// Where the written demonstration starts (x forward, z up), as the shipped one.
const OFFSET: [f64; 2] = [0.5, 0.6];

struct Rng(u64);
impl Rng {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
    fn normal(&mut self) -> f64 {
        let (u, v) = (self.next().max(1e-300), self.next());
        (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
    }
}

struct Spline {
    t: f64,
    /// Control points per dimension, the first three and last two fixed.
    n: usize,
}

impl Spline {
    fn inner(&self) -> usize {
        self.n - 2
    }

    /// Interior control points (x then z, about (0, 0)) -> position, velocity at t.
    fn eval(&self, params: &[f64], t: f64) -> ([f64; 2], [f64; 2]) {
        let inner = self.inner();
        let mut out = ([0.0; 2], [0.0; 2]);
        for d in 0..2 {
            let mut pts = vec![0.0; 3];
            pts.extend((0..inner).map(|i| params[d * inner + i]));
            let last = params[d * inner + inner - 1];
            pts.extend([last, last]);
            let segs = pts.len() - 3;
            let h = self.t / segs as f64;
            let s = (t / h).clamp(0.0, segs as f64 - 1e-12);
            let j = s.floor() as usize;
            let u = s - j as f64;
            let (p0, p1, p2, p3) = (pts[j], pts[j + 1], pts[j + 2], pts[j + 3]);
            let b = [
                (1.0 - u).powi(3) / 6.0,
                (3.0 * u.powi(3) - 6.0 * u * u + 4.0) / 6.0,
                (-3.0 * u.powi(3) + 3.0 * u * u + 3.0 * u + 1.0) / 6.0,
                u.powi(3) / 6.0,
            ];
            let db = [
                -(1.0 - u).powi(2) / 2.0,
                (9.0 * u * u - 12.0 * u) / 6.0,
                (-9.0 * u * u + 6.0 * u + 3.0) / 6.0,
                u * u / 2.0,
            ];
            out.0[d] = b[0] * p0 + b[1] * p1 + b[2] * p2 + b[3] * p3;
            out.1[d] = (db[0] * p0 + db[1] * p1 + db[2] * p2 + db[3] * p3) / h;
        }
        out
    }

    fn trajectory(&self, params: &[f64]) -> Trajectory {
        let steps = (self.t / DT).round() as usize;
        let mut tr = Trajectory::zeros(steps, 2, DT);
        for j in 0..steps {
            let (p, v) = self.eval(params, (j + 1) as f64 * DT);
            for d in 0..2 {
                tr.positions[(j, d)] = p[d];
                tr.velocities[(j, d)] = v[d];
            }
        }
        tr
    }
}

struct Scored {
    f: f64,
    rise: f64,
    d_mm: f64,
    caught: bool,
    v_share: f64,
    acc: f64,
}

struct Scorer<'a> {
    spline: &'a Spline,
    task: &'a BallInCup,
    geometry: &'a Geometry,
    relaxed: &'a IiwaSettings,
    v_share: f64,
    acc: f64,
    /// The miss aimed at (mm, signed): 0 looks for a catch.
    target_d: f64,
    /// `DESIGN_CUP_CAPS`: cap the cup's own peak speed (m/s) and
    /// acceleration (m/s^2) instead of the joints' (no IK: the bound of
    /// the physics alone, whatever the arm).
    cup_caps: Option<(f64, f64)>,
    /// `DESIGN_VIRTUAL_ARM=1`: the ball is simulated on the cup path the
    /// virtual arm executes ([`executed`]), scored as the virtual camera
    /// scores (a hit on the rim is a miss), not on the commanded path.
    virtual_arm: bool,
    /// The virtual servo's lag (s): `psearch iiwa-sim`'s default.
    servo_lag_s: f64,
    /// The scales of [`Scorer::score`] (empty: the path itself).
    robust: Vec<f64>,
}

impl Scorer<'_> {
    /// [`Scorer::score_one`] averaged over the path scaled by each of
    /// `robust` (`DESIGN_ROBUST=0.97,1,1.03`: a swing that still catches
    /// when it is a little weaker or stronger, a wider target for the
    /// learner), reported at the middle scale.
    fn score(&self, params: &[f64]) -> Scored {
        if self.robust.is_empty() {
            return self.score_one(params);
        }
        let scored: Vec<Scored> = self
            .robust
            .iter()
            .map(|c| self.score_one(&params.iter().map(|p| p * c).collect::<Vec<_>>()))
            .collect();
        let f = scored.iter().map(|s| s.f).sum::<f64>() / scored.len() as f64;
        let mut middle = scored.into_iter().nth(self.robust.len() / 2).unwrap();
        middle.f = f;
        middle
    }

    fn score_one(&self, params: &[f64]) -> Scored {
        let bad = Scored {
            f: f64::NEG_INFINITY,
            rise: f64::NAN,
            d_mm: f64::NAN,
            caught: false,
            v_share: f64::NAN,
            acc: f64::NAN,
        };
        let tr = self.spline.trajectory(params);
        let simulated = if self.virtual_arm {
            let s = self.relaxed;
            let Some(path) = plan(&tr, self.geometry, s.limits(), s.period())
                .ok()
                .and_then(|p| executed(&p, self.geometry, DT, self.servo_lag_s))
            else {
                return bad;
            };
            path
        } else {
            tr.clone()
        };
        let Ok((m, rec)) = self.task.record(&simulated) else {
            return bad;
        };
        // How high the ball rose above the cup (m): the swing-up, which
        // guides the search while the ball does not come down near the cup.
        let rise = rec
            .samples
            .iter()
            .map(|s| s.ball[1] - s.cup[1])
            .fold(f64::NEG_INFINITY, f64::max);
        let (v_share, acc, over_v, over_a) = if let Some((v_cap, a_cap)) = self.cup_caps {
            let (v, a) = cup_peaks(&tr);
            (v, a, (v / v_cap - 1.0).max(0.0), (a / a_cap - 1.0).max(0.0))
        } else {
            let s = self.relaxed;
            let Ok(r) = plan(&tr, self.geometry, s.limits(), s.period())
                .and_then(|p| check(&p, &self.geometry.chain, s.limits()))
            else {
                return bad;
            };
            let v_share = r.peak_velocity_share.iter().cloned().fold(0.0, f64::max);
            let acc = r
                .peak_acceleration_rad_s2
                .iter()
                .cloned()
                .fold(0.0, f64::max);
            (
                v_share,
                acc,
                (v_share / self.v_share - 1.0).max(0.0),
                (acc / self.acc - 1.0).max(0.0),
            )
        };
        let size: f64 = params.iter().map(|p| p * p).sum::<f64>();
        let mut f = -0.001 * (m.d_mm - self.target_d).abs().min(2000.0).powi(2)
            - 1000.0 * (over_v + over_a)
            - 5.0 * size
            + 300.0 * rise.min(0.15);
        f -= 200.0 * (m.t_c - (self.spline.t - 0.4)).max(0.0);
        if self.target_d == 0.0
            && m.caught
            && m.catch_time.is_some_and(|t| t <= self.spline.t - 0.2)
        {
            f += 100.0;
        }
        Scored {
            f,
            rise,
            d_mm: m.d_mm,
            caught: m.caught,
            v_share,
            acc,
        }
    }
}

/// The cup path the virtual arm executes for `plan` and the virtual
/// camera simulates (`psearch iiwa-sim`'s defaults): each servo sample is
/// the target for one period of the server's cycles ([`ServoStep::follow`]
/// behind the servo lag `tau`, s); forward kinematics to the cup, sampled
/// as the camera samples.
fn executed(plan: &JointPlan, geometry: &Geometry, dt: f64, tau: f64) -> Option<Trajectory> {
    ExecutedMotion::followed(plan, &geometry.chain, &ServoStep::KST, tau)
        .to_trajectory(geometry.origin, dt)
}

/// The cup path's peak speed (m/s) and acceleration (m/s^2, finite
/// differences of the velocities, from rest).
fn cup_peaks(tr: &Trajectory) -> (f64, f64) {
    let (mut cup_v, mut cup_a) = (0.0f64, 0.0f64);
    for j in 0..tr.steps() {
        let v = tr.velocities.row(j);
        cup_v = cup_v.max(v.norm());
        let dv = if j > 0 {
            (v - tr.velocities.row(j - 1)).norm()
        } else {
            v.norm()
        };
        cup_a = cup_a.max(dv / DT);
    }
    (cup_v, cup_a)
}

/// CONFIG's `[task]` table as the iiwa task's config.
fn task_config(config: impl AsRef<std::path::Path>) -> IiwaTaskConfig {
    let text = std::fs::read_to_string(config).expect("config");
    let table: toml::Table = toml::from_str(&text).expect("toml");
    let mut t = table["task"].as_table().unwrap().clone();
    t.remove("type");
    toml::Value::Table(t).try_into().expect("task")
}

fn arg<T: std::str::FromStr>(args: &[String], i: usize, default: T) -> T {
    args.get(i).and_then(|s| s.parse().ok()).unwrap_or(default)
}

/// `--pump`: the swing-up alone, by energy pumping on a pendulum model
/// (string + ball radius): the cup accelerates at most `a_max` (m/s^2)
/// horizontally, against the ball's swing, its speed kept under `v_max`
/// (m/s) and drawn back to x = 0; then at rest. Returns the path.
fn pump_path(t_s: f64, a_max: f64, v_max: f64, length: f64) -> Trajectory {
    let g = 9.81;
    let steps = (t_s / DT).round() as usize;
    let mut tr = Trajectory::zeros(steps, 2, DT);
    let (mut th, mut om) = (0.0f64, 0.0f64);
    let (mut x, mut v) = (0.0f64, 0.0f64);
    let h = 1e-4;
    let per = (DT / h).round() as usize;
    let stop = t_s - 0.6;
    for j in 0..steps {
        for k in 0..per {
            let t = (j * per + k) as f64 * h;
            // Ramp in over 0.1 s so the path starts at rest (no jerk spike).
            let ramp = (t / 0.1).min(1.0);
            let mut u = if t < stop {
                // The ball's horizontal velocity relative to the cup: the
                // pseudo-force -u does work -u L om cos(th) on the swing, so
                // u against it feeds energy in (a push to start it).
                let s = om * th.cos();
                let drive = if t < 0.15 { -1.0 } else { (s / 0.05).tanh() };
                -a_max * ramp * drive - 4.0 * x - 2.0 * v
            } else {
                // Brake to rest.
                -(v / 0.05).clamp(-a_max, a_max)
            };
            u = u.clamp(-a_max, a_max);
            if (v >= v_max && u > 0.0) || (v <= -v_max && u < 0.0) {
                u = 0.0;
            }
            let al = -(g / length) * th.sin() - (u / length) * th.cos();
            om += al * h;
            th += om * h;
            v += u * h;
            x += v * h;
        }
        tr.positions[(j, 0)] = x;
        tr.velocities[(j, 0)] = v;
    }
    tr
}

fn pump_mode(args: &[String]) {
    let config = &args[2];
    let t_s: f64 = arg(args, 3, 4.0);
    let a_max: f64 = arg(args, 4, 2.0);
    let v_max: f64 = arg(args, 5, 0.4);
    let length: f64 = arg(args, 6, 0.34);
    let (q2, b): (f64, f64) = (arg(args, 7, -10.0), arg(args, 8, 90.0));
    let mut task = task_config(config);
    task.address = "127.0.0.1:30001".into();
    task.safety = Default::default();
    task.safety.acceleration_limit_rad_s2 = 1e3;
    task.safety.velocity_fraction = 1.0;
    let relaxed = IiwaSettings::new(&task, &BuildOptions::default()).expect("valid");
    let mut geometry = relaxed.geometry().clone();
    geometry.nominal = joints_from_deg(&[0.0, q2, 0.0, -b, 0.0, -(q2 + b), 0.0]);
    let tool = geometry.chain.tool(&geometry.nominal).translation.vector;
    geometry.origin = Vector3::new(tool.x, 0.0, tool.z);
    let tr = pump_path(t_s, a_max, v_max, length);
    let sim = BallInCup::new(&BallInCupConfig::default()).expect("default config is valid");
    let (m, rec) = sim.record(&tr).expect("simulates");
    let rise = rec
        .samples
        .iter()
        .map(|s| s.ball[1] - s.cup[1])
        .fold(f64::NEG_INFINITY, f64::max);
    let gate = plan(&tr, &geometry, relaxed.limits(), relaxed.period())
        .and_then(|p| check(&p, &geometry.chain, relaxed.limits()));
    let (vs, ac) = match &gate {
        Ok(r) => (
            r.peak_velocity_share.iter().cloned().fold(0.0, f64::max),
            r.peak_acceleration_rad_s2
                .iter()
                .cloned()
                .fold(0.0, f64::max),
        ),
        Err(_) => (f64::NAN, f64::NAN),
    };
    let xr = (0..tr.steps()).map(|j| tr.positions[(j, 0)]);
    let (lo, hi) = xr.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
        (a.min(x), b.max(x))
    });
    println!(
        "pump T {t_s} s a_max {a_max} m/s^2 v_max {v_max} m/s L {length} m at q2 {q2} b {b}: \
         ball rises {rise:.3} m above the cup (the rim is {:.3} m above the knot), cup x {lo:.3}..{hi:.3} m, \
         d {:.1} mm, gate peaks: v share {vs:.3}, acc {ac:.2} rad/s^2{}",
        BallInCupConfig::default().cup_depth,
        m.d_mm,
        gate.err().map(|e| format!(" ({e})")).unwrap_or_default()
    );
}

/// `--check CONFIG A1 .. A7 [SCALE]`: the gate's peaks (speed share and
/// acceleration of every joint) for CONFIG's initial mean, weights scaled by
/// SCALE, at the nominal posture A1..A7 (deg), the path's start on its tool
/// point, and its d in the simulation on the commanded path; then those
/// weights as a config's `weights` line.
fn check_mode(args: &[String]) {
    let config = std::path::Path::new(&args[2]);
    let deg: [f64; 7] = std::array::from_fn(|i| arg(args, 3 + i, 0.0));
    let scale: f64 = arg(args, 10, 1.0);
    let loaded = psearch_core::Experiment::load(config, &[], &registry()).expect("config");
    let policy = loaded
        .experiment
        .build_policy(&loaded.context)
        .expect("policy");
    let theta = policy.initial_theta() * scale;
    let tr = policy.rollout(&theta).expect("rollout");
    let mut task = task_config(config);
    // The config's workspace box stays (it describes the cell).
    let workspace = (task.safety.workspace_min_m, task.safety.workspace_max_m);
    task.safety = Default::default();
    (task.safety.workspace_min_m, task.safety.workspace_max_m) = workspace;
    task.safety.acceleration_limit_rad_s2 = 1e3;
    task.safety.velocity_fraction = 1.0;
    let relaxed = IiwaSettings::new(&task, &BuildOptions::default()).expect("valid");
    let mut geometry = relaxed.geometry().clone();
    geometry.nominal = joints_from_deg(&deg);
    let tool = geometry.chain.tool(&geometry.nominal);
    let (x0, z0) = (tr.positions[(0, 0)], tr.positions[(0, 1)]);
    geometry.origin = tool.translation.vector - Vector3::new(x0, 0.0, z0);
    geometry.orientation = tool.rotation;
    let sim = BallInCup::new(&BallInCupConfig::default()).expect("default config is valid");
    let m = sim.evaluate(&tr).expect("simulates");
    match plan(&tr, &geometry, relaxed.limits(), relaxed.period())
        .and_then(|p| check(&p, &geometry.chain, relaxed.limits()))
    {
        Ok(r) => println!(
            "posture {deg:?} scale {scale}: tool at {:.3?} m, origin_m {:.4?}, d {:.1} mm; \
             speed shares {:.2?}, accelerations {:.1?} rad/s^2",
            tool.translation.vector.as_slice(),
            geometry.origin.as_slice(),
            m.d_mm,
            r.peak_velocity_share,
            r.peak_acceleration_rad_s2
        ),
        Err(e) => println!("posture {deg:?}: {e}"),
    }
    // The weights checked, for a config's `weights` key.
    let weights: Vec<String> = theta.iter().map(|w| format!("{w:.6}")).collect();
    println!("weights = [{}]", weights.join(", "));
}

// A research program, not an API example: it moves out of the library (issue 29).
#[allow(clippy::too_many_lines)]
fn main() {
    // Keep the policy crate's typetag registrations linked.
    std::hint::black_box(psearch_policies::Demonstration::parse as fn(&str) -> _);
    // And the explorer and updater ones, for --check's Experiment::load.
    std::hint::black_box(psearch_explorers::smoothness_metric as fn(usize) -> _);
    std::hint::black_box(psearch_updaters::Power::new as fn(_) -> _);
    let args: Vec<String> = std::env::args().collect();
    if args.get(1).map(String::as_str) == Some("--pump") {
        return pump_mode(&args);
    }
    if args.get(1).map(String::as_str) == Some("--check") {
        return check_mode(&args);
    }
    let config = args
        .get(1)
        .cloned()
        .unwrap_or("experiments/iiwa/ball-in-cup-virtual.toml".into());
    let out = args.get(2).cloned().unwrap_or("demo-gate.csv".into());
    let t_s: f64 = arg(&args, 3, 3.5);
    let seed: u64 = arg(&args, 4, 1);
    let iters: usize = arg(&args, 5, 4000);
    let q2: f64 = arg(&args, 6, -10.0);
    let b: f64 = arg(&args, 7, 90.0);
    let v_target: f64 = arg(&args, 8, 0.42);
    let a_target: f64 = arg(&args, 9, 4.2);

    let mut task = task_config(&config);
    task.address = "127.0.0.1:30001".into();
    // The gate's defaults, in the config's workspace box (it describes the cell).
    let workspace = (task.safety.workspace_min_m, task.safety.workspace_max_m);
    task.safety = Default::default();
    (task.safety.workspace_min_m, task.safety.workspace_max_m) = workspace;
    let defaults = IiwaSettings::new(&task, &BuildOptions::default()).expect("valid");
    task.safety.acceleration_limit_rad_s2 = 1e3;
    task.safety.velocity_fraction = 1.0;
    let relaxed = IiwaSettings::new(&task, &BuildOptions::default()).expect("valid");
    let mut geometry = relaxed.geometry().clone();
    // DESIGN_A1_DEG = 90 turns the arm so that the swing's x is tangential
    // to A1 (made by A1 on the arm's reach) instead of along the arm.
    let a1: f64 = std::env::var("DESIGN_A1_DEG")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(0.0);
    geometry.nominal = joints_from_deg(&[a1, q2, 0.0, -b, 0.0, -(q2 + b), 0.0]);
    let tool_pose = geometry.chain.tool(&geometry.nominal);
    let tool = tool_pose.translation.vector;
    geometry.origin = tool;
    geometry.orientation = tool_pose.rotation;

    let virtual_arm = std::env::var("DESIGN_VIRTUAL_ARM").is_ok_and(|v| v == "1");
    let sim = BallInCup::new(&BallInCupConfig {
        // DESIGN_RIM_CONTACT=0: the literal rim-height crossing instead
        // (no plateau at the rim for the search).
        score_at_rim_contact: virtual_arm
            && std::env::var("DESIGN_RIM_CONTACT").map_or(true, |v| v != "0"),
        ..BallInCupConfig::default()
    })
    .expect("default config is valid");
    let spline = Spline {
        t: t_s,
        n: ((t_s / arg(&args, 12, 0.27)).round() as usize) + 3,
    };
    let scorer = Scorer {
        spline: &spline,
        task: &sim,
        geometry: &geometry,
        relaxed: &relaxed,
        v_share: v_target,
        acc: a_target,
        target_d: arg(&args, 11, 0.0),
        virtual_arm,
        servo_lag_s: SimOptions::default().servo_time_constant_s,
        robust: std::env::var("DESIGN_ROBUST").map_or(vec![], |v| {
            v.split(',')
                .map(|x| x.parse().expect("DESIGN_ROBUST: scales"))
                .collect()
        }),
        cup_caps: std::env::var("DESIGN_CUP_CAPS").ok().map(|v| {
            let caps: Vec<f64> = v.split(',').map(|x| x.parse().expect("V,A")).collect();
            let [v_cap, a_cap] = caps[..] else {
                panic!("DESIGN_CUP_CAPS: two numbers V,A, got {v:?}")
            };
            (v_cap, a_cap)
        }),
    };
    let inner = spline.inner();
    let mut rng = Rng(0x9E37_79B9_7F4A_7C15 ^ seed.wrapping_mul(0x2545_F491_4F6C_DD1D));
    // Start: pumping at the pendulum's frequency with a growing amplitude.
    let f0 = (9.81f64 / 0.34).sqrt() / (2.0 * std::f64::consts::PI);
    let seg = spline.t / (spline.n + 1 - 3) as f64;
    let amp0: f64 = arg(&args, 10, 0.01);
    let mut best: Vec<f64> = (0..2 * inner)
        .map(|k| {
            let (d, i) = (k / inner, k % inner);
            let t = (i as f64 + 1.5) * seg;
            if d == 0 {
                amp0 * (1.0 + t) * (2.0 * std::f64::consts::PI * f0 * t).sin()
            } else {
                0.0
            }
        })
        .collect();
    // [PUMP_A PUMP_V]: start from the energy-pumping swing-up instead
    // (its x path at the control points' times; z at rest).
    if let (Some(a), Some(v)) = (
        args.get(13).and_then(|s| s.parse::<f64>().ok()),
        args.get(14).and_then(|s| s.parse::<f64>().ok()),
    ) {
        let pumped = pump_path(spline.t, a, v, 0.34);
        for (i, x) in best.iter_mut().take(inner).enumerate() {
            let t = (i as f64 + 1.0) * seg;
            let j = ((t / DT).round() as usize).min(pumped.steps() - 1);
            *x = pumped.positions[(j, 0)];
        }
    }
    // DESIGN_INIT=FILE: start from the control points an earlier search
    // wrote (OUT.csv.params), e.g. a path found under DESIGN_CUP_CAPS.
    if let Ok(file) = std::env::var("DESIGN_INIT") {
        let text = std::fs::read_to_string(&file).expect("DESIGN_INIT file");
        let init: Vec<f64> = text
            .split_whitespace()
            .map(|x| x.parse().expect("a number"))
            .collect();
        assert_eq!(init.len(), best.len(), "DESIGN_INIT: the same T and KNOT_S");
        best = init;
    }
    let mut sb = scorer.score(&best);
    let mut sigma = 0.02;
    for it in 0..iters {
        let cand: Vec<f64> = best.iter().map(|x| x + sigma * rng.normal()).collect();
        let s = scorer.score(&cand);
        if s.f > sb.f {
            best = cand;
            sb = s;
            sigma *= 1.5;
        } else {
            sigma *= 0.9;
        }
        sigma = sigma.clamp(0.002, 0.05);
        if it % 250 == 0 {
            eprintln!(
                "{it:5} f {:10.2} rise {:.3} m d {:8.2} mm caught {} v share {:.2} acc {:.2} sigma {sigma:.4}",
                sb.f, sb.rise, sb.d_mm, sb.caught, sb.v_share, sb.acc
            );
        }
    }
    // The gate at its defaults, on the found path itself.
    let tr = spline.trajectory(&best);
    let (cup_v, cup_a) = cup_peaks(&tr);
    println!("cup: peak speed {cup_v:.3} m/s, peak acceleration {cup_a:.2} m/s^2");
    let verdict = plan(&tr, &geometry, defaults.limits(), defaults.period())
        .and_then(|p| check(&p, &geometry.chain, defaults.limits()));
    // Under DESIGN_CUP_CAPS the searched peaks are the cup's.
    let (v_unit, a_unit) = if scorer.cup_caps.is_some() {
        ("cup speed (m/s)", "m/s^2")
    } else {
        ("v share", "rad/s^2")
    };
    println!(
        "T {t_s} s posture q2 {q2} b {b} seed {seed}: rise {:.3} m, d {:.2} mm caught {} peak {v_unit} {:.3} peak acc {:.3} {a_unit}; default gate: {}",
        sb.rise,
        sb.d_mm,
        sb.caught,
        sb.v_share,
        sb.acc,
        match &verdict {
            Ok(_) => "passes".to_string(),
            Err(r) => format!("refuses: {r}"),
        }
    );
    println!(
        "origin_m = [{:.4}, {:.4}, {:.4}]",
        tool.x - OFFSET[0],
        tool.y,
        tool.z - OFFSET[1]
    );
    let mut csv = String::from("t,x,z\n");
    let rows = (spline.t / DT).round() as usize;
    for j in 0..=rows {
        let t = j as f64 * DT;
        let (p, _) = spline.eval(&best, t);
        csv.push_str(&format!(
            "{t:.3},{:.6},{:.6}\n",
            p[0] + OFFSET[0],
            p[1] + OFFSET[1]
        ));
    }
    std::fs::write(&out, csv).expect("write the demo");
    let params: Vec<String> = best.iter().map(|x| format!("{x:.9}")).collect();
    std::fs::write(format!("{out}.params"), params.join(" ")).expect("write the params");
    eprintln!("wrote {out}");
}

fn registry() -> psearch_core::Registry {
    psearch_core::Registry::new()
        .with(psearch_policies::register)
        .with(psearch_explorers::register)
        .with(psearch_updaters::register)
        .with(psearch_tasks::register)
        .with(psearch_adapters::register)
}
