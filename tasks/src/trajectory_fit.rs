//! The trajectory-fitting benchmark (the paper's Fig. 3, Kober's PoWER
//! motor-primitive benchmark; ../shared/benchmarks/trajectory-fit.md):
//!
//!   r_i = exp(-(g_i - x_i)^2),   Q_i = (1/N) sum_{j >= i} r_j,
//!
//! with g_i = sin(i / 23) for sample i = 1..N. The rewards are reported
//! already divided by N, so the return Q_1 is the normalized return Q(0)/T
//! (1.0 is a perfect fit); PoWER is invariant to that scale.

use std::path::PathBuf;

use psearch_core::error::check;
use psearch_core::nalgebra::DVector;
use psearch_core::report::{ReportSection, RunView, SectionBody};
use psearch_core::{
    BuildContext, BuildOptions, Error, Outcome, Result, Rewards, Task, TaskConfig, Trajectory,
};
use serde::{Deserialize, Serialize};

/// The goal trajectory g_i, the same for every dimension.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Target {
    /// g_i = amplitude sin(i / divisor), i = 1..N (the sample index, not seconds).
    Sine {
        /// Samples per radian (default 23, the benchmark's).
        #[serde(default = "d_divisor")]
        divisor: f64,
        /// Amplitude (default 1).
        #[serde(default = "d_amplitude")]
        amplitude: f64,
    },
    /// g_i given explicitly, one value per sample.
    Values {
        /// g_1..g_N, one per trajectory sample.
        values: Vec<f64>,
    },
    /// g_i from a file with one number per line (relative to the config).
    File {
        /// The file, relative to the config's folder unless absolute.
        path: PathBuf,
    },
}

fn d_divisor() -> f64 {
    23.0
}
fn d_amplitude() -> f64 {
    1.0
}

impl Default for Target {
    fn default() -> Self {
        Target::Sine {
            divisor: d_divisor(),
            amplitude: d_amplitude(),
        }
    }
}

/// `[task] type = "trajectory-fit"`.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrajectoryFitConfig {
    /// The goal trajectory (default: the benchmark's sin(i / 23)).
    #[serde(default)]
    pub target: Target,
}

#[typetag::serde(name = "trajectory-fit")]
impl TaskConfig for TrajectoryFitConfig {
    fn build(&self, ctx: &BuildContext<'_>) -> Result<Box<dyn Task>> {
        let policy = ctx.policy()?;
        let options = ctx.options;
        Ok(Box::new(TrajectoryFit::new(
            &self.target,
            policy.steps(),
            options,
        )?))
    }

    /// The target and the mean's trajectory (first dimension) before
    /// learning, at up to three updates in between and at the end, each with
    /// its return.
    fn report_section(&self, run: &RunView<'_>) -> Result<Option<ReportSection>> {
        let policy = run.loaded.experiment.build_policy(&run.loaded.context)?;
        let mut task = TrajectoryFit::new(&self.target, policy.steps(), &run.loaded.context)?;
        let mut lines: Vec<(String, Vec<(f64, f64)>)> = vec![(
            "target g_i".into(),
            task.target()
                .iter()
                .enumerate()
                .map(|(i, g)| (i as f64, *g))
                .collect(),
        )];
        let mut picks: Vec<(String, DVector<f64>)> =
            vec![("initial mean".into(), policy.initial_theta())];
        if let Some(first) = run.rollouts.first().filter(|r| !r.explored) {
            picks[0].1 = DVector::from_column_slice(&first.theta);
        }
        let n = run.updates.len();
        let mut chosen: Vec<usize> = [n / 8, n / 4, n / 2]
            .into_iter()
            .filter(|&i| i + 1 < n)
            .collect();
        chosen.dedup();
        for i in chosen {
            let (after, th) = &run.updates[i];
            picks.push((
                format!("mean after rollout {after}"),
                DVector::from_column_slice(th),
            ));
        }
        if let Some(th) = run.final_theta {
            picks.push(("final mean".into(), DVector::from_column_slice(th)));
        }
        for (label, theta) in picks {
            let traj = policy.rollout(&theta)?;
            // The task's own return: its rewards' sum.
            task.execute(&traj, 0)?;
            let fit: f64 = task.rewards.iter().sum();
            lines.push((
                format!("{label} (return {fit:.3})"),
                (0..traj.positions.nrows())
                    .map(|i| (i as f64, traj.positions[(i, 0)]))
                    .collect(),
            ));
        }
        Ok(Some(ReportSection {
            heading: "Target and the mean's trajectory".into(),
            body: SectionBody::Lines {
                intro_html: "<p>The mean's trajectory (dimension 1) before learning, at a few updates and at the end, against the target g_i.</p>".into(),
                x_label: "sample i".into(),
                y_label: "position".into(),
                lines,
            },
            style: None,
            script: None,
        }))
    }
}

/// The live benchmark: a checked goal trajectory, one value per sample,
/// and a reward buffer reused across rollouts.
#[derive(Debug, Clone)]
pub struct TrajectoryFit {
    target: Vec<f64>,
    rewards: Vec<f64>,
}

impl TrajectoryFit {
    /// Evaluates `target` for a policy of `steps` samples (reading a file
    /// relative to `ctx.base_dir`) and checks it: one finite value per sample.
    pub fn new(target: &Target, steps: usize, ctx: &BuildOptions) -> Result<Self> {
        let values: Vec<f64> = match target {
            Target::Sine { divisor, amplitude } => {
                let divisor = check::positive("target.divisor", *divisor)?;
                let amplitude = check::finite("target.amplitude", *amplitude)?;
                (1..=steps)
                    .map(|i| amplitude * (i as f64 / divisor).sin())
                    .collect()
            }
            Target::Values { values } => {
                check::length("target.values", values.len(), steps)?;
                check::all_finite("target.values", values)?;
                values.clone()
            }
            Target::File { path } => {
                let path = ctx.resolve(path);
                let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
                // Numbered before blank lines are dropped: errors name the
                // file's own line.
                let values = text
                    .lines()
                    .enumerate()
                    .map(|(i, l)| (i + 1, l.trim()))
                    .filter(|(_, l)| !l.is_empty())
                    .map(|(no, l)| match l.parse::<f64>() {
                        Ok(v) if v.is_finite() => Ok(v),
                        Ok(_) => Err(Error::param(
                            "target.path",
                            format!("{}: line {no}: `{l}` is not finite", path.display()),
                        )),
                        Err(_) => Err(Error::param(
                            "target.path",
                            format!("{}: line {no}: `{l}` is not a number", path.display()),
                        )),
                    })
                    .collect::<Result<Vec<f64>>>()?;
                if values.len() != steps {
                    return Err(Error::param(
                        "target.path",
                        format!(
                            "{}: must have {steps} values (one per trajectory sample), got {}",
                            path.display(),
                            values.len()
                        ),
                    ));
                }
                values
            }
        };
        Ok(TrajectoryFit {
            rewards: vec![0.0; steps],
            target: values,
        })
    }

    /// g_1..g_N.
    pub fn target(&self) -> &[f64] {
        &self.target
    }
}

impl Task for TrajectoryFit {
    fn execute(&mut self, trajectory: &Trajectory, rollout: usize) -> Result<Outcome> {
        let n = self.target.len();
        if trajectory.steps() != n {
            return Err(Error::Dimension {
                what: "trajectory-fit samples".into(),
                expected: n,
                got: trajectory.steps(),
            });
        }
        let scale = 1.0 / n as f64;
        for i in 0..n {
            let mut sq = 0.0;
            for d in 0..trajectory.dims() {
                let x = trajectory.positions[(i, d)];
                if !x.is_finite() {
                    return Err(Error::Task(format!(
                        "rollout {rollout}: position {x} at sample {i}, dimension {d}"
                    )));
                }
                sq += (self.target[i] - x).powi(2);
            }
            self.rewards[i] = (-sq).exp() * scale;
        }
        Ok(Outcome::new(Rewards::Linear(self.rewards.clone())))
    }

    fn try_clone(&self) -> Option<Box<dyn Task>> {
        Some(Box::new(self.clone()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use psearch_core::PolicyRepresentation;
    use psearch_core::nalgebra::DVector;
    use psearch_policies::{Ijspeert, IjspeertConfig};

    #[test]
    fn initial_policy_return_is_the_benchmarks_0_59180() {
        // trajectory-fit.md: zero weights, no exploration, return 0.59180 to 5 digits.
        let p = Ijspeert::new(&IjspeertConfig::default(), &BuildOptions::default()).unwrap();
        let mut task =
            TrajectoryFit::new(&Target::default(), p.steps(), &BuildOptions::default()).unwrap();
        let tr = p.rollout(&DVector::zeros(10)).unwrap();
        let out = task.execute(&tr, 0).unwrap();
        let Rewards::Linear(r) = out.rewards else {
            panic!("linear rewards")
        };
        let ret: f64 = r.iter().sum();
        assert!((ret - 0.59180).abs() < 5e-6, "return {ret}");
    }

    #[test]
    fn perfect_fit_scores_one_and_mismatches_are_errors() {
        let ctx = BuildOptions::default();
        let mut task = TrajectoryFit::new(
            &Target::Values {
                values: vec![0.5, -0.5],
            },
            2,
            &ctx,
        )
        .unwrap();
        let mut tr = Trajectory::zeros(2, 1, 0.1);
        tr.positions[(0, 0)] = 0.5;
        tr.positions[(1, 0)] = -0.5;
        let Rewards::Linear(r) = task.execute(&tr, 0).unwrap().rewards else {
            panic!()
        };
        assert_eq!(r.iter().sum::<f64>(), 1.0);
        assert!(task.execute(&Trajectory::zeros(3, 1, 0.1), 0).is_err());
        tr.positions[(1, 0)] = f64::NAN;
        assert!(
            task.execute(&tr, 4)
                .unwrap_err()
                .to_string()
                .contains("rollout 4")
        );
        let e = TrajectoryFit::new(&Target::Values { values: vec![0.5] }, 2, &ctx)
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("target"), "{e}");
    }

    #[test]
    fn bad_targets_name_the_entry_or_the_file_line() {
        let ctx = BuildOptions::default();
        let e = TrajectoryFit::new(
            &Target::Values {
                values: vec![0.5, f64::INFINITY, 0.0],
            },
            3,
            &ctx,
        )
        .unwrap_err()
        .to_string();
        assert!(e.starts_with("target.values[1]: must be finite"), "{e}");
        let dir = std::env::temp_dir().join(format!("psearch-target-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("g.txt");
        let at = |text: &str| {
            std::fs::write(&file, text).unwrap();
            TrajectoryFit::new(&Target::File { path: file.clone() }, 3, &ctx)
        };
        // Blank lines count: the bad value is on the file's line 4.
        for (text, want) in [
            ("0\n\n1\nx\n", "line 4: `x` is not a number"),
            ("0\n\n1\ninf\n", "line 4: `inf` is not finite"),
        ] {
            let e = at(text).unwrap_err().to_string();
            assert!(
                e.starts_with("target.path: ")
                    && e.contains(&file.display().to_string())
                    && e.contains(want),
                "{e}"
            );
        }
        let e = at("0\n1\n").unwrap_err().to_string();
        assert!(
            e.starts_with("target.path: ")
                && e.contains("must have 3 values")
                && e.contains("got 2"),
            "{e}"
        );
        assert_eq!(at("0\n\n1\n2\n").unwrap().target(), &[0.0, 1.0, 2.0]);
    }
}
