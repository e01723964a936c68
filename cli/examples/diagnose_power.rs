//! Diagnostic: step a run and, at every update, decompose PoWER's full-W_t
//! step in the Sigma-whitened basis.
use nalgebra::{DMatrix, DVector};
use psearch::{Experiment, linalg};
use std::path::Path;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let overrides: Vec<String> = args[3..].to_vec();
    let loaded = Experiment::load(Path::new(&args[1]), &overrides).unwrap();
    let seed: u64 = args[2].parse().unwrap();
    let mut learner = loaded.experiment.build(&loaded.context).unwrap();
    learner.reseed(seed).unwrap();
    let k = learner.policy().kernels();
    let dims = learner.policy().dims();
    for _ in 0..40 {
        if learner.is_done() { break; }
        let theta_before = learner.theta().clone();
        let cov = learner.explorer().covariance().clone();
        let r = learner.step().unwrap();
        let m = r.measurement.clone();
        let idx = r.index;
        let theta_after = learner.theta().clone();
        let step = &theta_after - &theta_before;
        // whitened step per dim
        let mut white = Vec::new();
        for d in 0..dims {
            let s = step.rows(d * k, k).into_owned();
            let coords = match cov.psi(d) { Some(p) => p.tr_mul(&s), None => s.clone() };
            let l = cov.lambda_block(d);
            white.push(DVector::from_fn(k, |i, _| coords[i] / l[i].sqrt()));
        }
        let maxw: Vec<f64> = white.iter().map(|w| w.amax()).collect();
        println!(
            "rollout {idx}: ret {:.3e} d {:?} |step/sigma|max x {:.1} z {:.1}  last-kernel x {:.3} speed {:?}",
            r_ret(&learner, idx), m.get("d_mm"), maxw[0], maxw[1], theta_after[k - 1], m.get("peak_commanded_speed")
        );
        let l0 = cov.lambda();
        let l1 = learner.explorer().covariance().lambda();
        let _ = l0;
        let ratios: Vec<String> = (0..k).map(|i| format!("{:.0e}", l1[i])).collect();
        println!("   lambda x {:?}", ratios);
        if std::env::var("DETAIL").is_ok() && (maxw[0] > 20.0 || maxw[1] > 20.0) {
            // Decompose sum_j G_j in the whitened basis.
            let reused = learner.best(10);
            for d in 0..dims {
                let mut g = DMatrix::zeros(k, k);
                for r in &reused {
                    if r.stats.matrices.len() > d { g += &r.stats.matrices[d]; }
                }
                let (vals, _) = linalg::symmetric_eigen(&g, "G").unwrap();
                let l = cov.lambda_block(d);
                let b = match cov.psi(d) { Some(p) => p.clone(), None => DMatrix::identity(k, k) } * DMatrix::from_diagonal(&l.map(|x| x.sqrt()));
                let mw = b.transpose() * &g * &b;
                let (wv, _) = linalg::symmetric_eigen(&mw, "M").unwrap();
                println!("  dim {d}: whitened eig {:?}", wv.iter().map(|v| format!("{v:.2e}")).collect::<Vec<_>>());
                println!("  lambda/lambda0 {:?}", l.iter().zip(learner.explorer().covariance().lambda_block(d).iter()).map(|(a,b)| format!("{:.2e}", a)).collect::<Vec<_>>());
                println!("  dim {d}: eig(sum G) min {:.3e} max {:.3e}", vals[0], vals[k - 1]);
                for r in &reused {
                    println!("   reused {} logret {:.2} tc {:?}", r.index, r.log_return(), r.measurement.get("t_c"));
                }
            }
        }
    }
}

fn r_ret(l: &psearch::Learner, i: usize) -> f64 { l.rollouts()[i].ret() }
