//! Criterion benchmark of one whole-body-controller step (dynamics, QP build and solve, commands) on the
//! Go2 at its home pose: all four feet in stance, and a trot phase (FR and RL in stance, FL and RR lifting).
//!
//! Run: `cargo bench -p tandem-core --bench wbc`.

use criterion::Criterion;
use std::hint::black_box;
use tandem_core::dynamics::NV;
use tandem_core::model::friction::FrictionParams;
use tandem_core::robot::RobotDescription;
use tandem_core::wbc::{home_configuration, Wbc, WbcGains};

fn bench(c: &mut Criterion) {
    let desc = RobotDescription::go2();
    let friction = FrictionParams {
        mu: 0.6,
        fz_max: 150.0,
    };
    let mut wbc = Box::new(Wbc::new(&desc, 9.81, friction, WbcGains::default(), 0.002).unwrap());
    let q = home_configuration(&desc);
    // A little motion, so that the velocity-dependent terms are not all zero.
    let v: [f64; NV] = core::array::from_fn(|i| 0.05 * ((i as f64) * 0.7).sin());
    for (name, contact) in [("stand", [true; 4]), ("trot", [true, false, false, true])] {
        let mut t = wbc.hold_targets(&q, contact, desc.total_mass()).unwrap();
        t.com[0] += 0.01;
        for l in 0..4 {
            if !contact[l] {
                t.foot[l][2] += 0.03;
            }
        }
        let (_, info) = wbc.step(&q, &v, &t).unwrap();
        println!(
            "{name}: QP {:?} in {} iterations",
            info.qp.status, info.qp.iterations
        );
        c.bench_function(&format!("wbc_step/{name}"), |b| {
            b.iter(|| black_box(wbc.step(&q, &v, black_box(&t))))
        });
    }
    println!("Wbc workspace: {} bytes", Wbc::BYTES);
}

fn main() {
    let mut c = Criterion::default().configure_from_args();
    bench(&mut c);
    c.final_summary();
}
