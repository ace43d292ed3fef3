//! One residual evaluation and one residual + sparse Jacobian evaluation of the
//! musculoskeletal model at a running state (MODEL.md 7).

// State vectors are assembled index by index, mirroring MODEL.md 3.4.
#![allow(clippy::needless_range_loop)]

use criterion::{Criterion, criterion_group, criterion_main};
use midsole::model::params::{X_ACT, X_LCE};
use midsole::model::{DynJacobian, ImplicitDynamics, Model, ModelDefaults, NU, NX};
use std::hint::black_box;

/// A mid-stance-like state: right foot on the ground, left foot in swing.
fn reference_state(m: &Model) -> ([f64; NX], [f64; NX], [f64; NU]) {
    let mut x = [0.0; NX];
    let q = [0.1, 0.0, -0.05, 0.3, -0.6, 0.1, -0.2, -1.2, -0.1];
    x[..9].copy_from_slice(&q);
    // lower the body until the right heel penetrates by 5 mm
    let c = m.contacts(&q, &[0.0; 9]);
    x[1] = -0.005 - c[0].p[1].min(c[1].p[1]);
    let qd = [3.5, -0.3, 0.4, -2.0, 3.0, -1.0, 4.0, -2.0, 1.0];
    x[9..18].copy_from_slice(&qd);
    for k in 0..NU {
        x[X_LCE + k] = 0.8 + 0.02 * k as f64;
        x[X_ACT + k] = 0.1 + 0.03 * k as f64;
    }
    let mut xdot = [0.0; NX];
    xdot[..9].copy_from_slice(&qd);
    for k in 9..NX {
        xdot[k] = 0.5 * ((k as f64) * 0.7).sin();
    }
    let u: [f64; NU] = std::array::from_fn(|k| 0.2 + 0.01 * k as f64);
    (x, xdot, u)
}

fn bench(c: &mut Criterion) {
    let m = Model::new(ModelDefaults::builtin().default_model(
        1.80,
        75.0,
        midsole::contact::law::paper_tab2("soft").unwrap(),
    ));
    let (x, xdot, u) = reference_state(&m);
    let p = m.pattern();
    let (mut jx, mut jxd, mut ju) = (vec![0.0; p.x.len()], vec![0.0; p.xdot.len()], vec![0.0; p.u.len()]);
    let mut f = [0.0; NX];
    c.bench_function("model residual", |b| {
        b.iter(|| m.eval(black_box(&x), black_box(&xdot), black_box(&u), &mut f, None))
    });
    c.bench_function("model residual + jacobian", |b| {
        b.iter(|| {
            m.eval(
                black_box(&x),
                black_box(&xdot),
                black_box(&u),
                &mut f,
                Some(DynJacobian { x: &mut jx, xdot: &mut jxd, u: &mut ju }),
            )
        })
    });
    let mut y = [0.0; 4];
    let mut dy = [0.0; 4 * NX];
    c.bench_function("model GRF outputs + jacobian", |b| b.iter(|| m.outputs_at(black_box(&x), &mut y, Some(&mut dy))));
    let hp = m.hessian_pattern().expect("model Hessian");
    let mu: [f64; NX] = std::array::from_fn(|k| ((k as f64) * 1.3).cos());
    let mut hv = vec![0.0; hp.z.len()];
    c.bench_function("model residual hessian", |b| {
        b.iter(|| m.residual_hessian(black_box(&x), black_box(&xdot), black_box(&u), black_box(&mu), &mut hv))
    });
    let nu = [0.3, -0.7, 0.2, 0.5];
    let mut hy = vec![0.0; hp.y.len()];
    c.bench_function("model GRF output hessian", |b| {
        b.iter(|| m.output_hessian(black_box(&x), black_box(&nu), &mut hy))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
