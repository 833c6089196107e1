//! Back-projection of a full KITTI-size depth map to a LiDAR-frame cloud
//! (target: under 2 ms on one core). Run: `cargo bench --bench cloud`.

use criterion::{criterion_group, criterion_main, Criterion};
use plpp::camera::Calibration;
use plpp::cloud::{depth_to_cloud, Frame};
use plpp::depth::DepthMap;

fn object_calib() -> Calibration {
    let text = "P0: 7.215377e+02 0 6.095593e+02 0 0 7.215377e+02 1.72854e+02 0 0 0 1 0
P1: 7.215377e+02 0 6.095593e+02 -3.875744e+02 0 7.215377e+02 1.72854e+02 0 0 0 1 0
P2: 7.215377e+02 0 6.095593e+02 4.485728e+01 0 7.215377e+02 1.72854e+02 2.163791e-01 0 0 1 2.745884e-03
P3: 7.215377e+02 0 6.095593e+02 -3.395242e+02 0 7.215377e+02 1.72854e+02 2.199936e+00 0 0 1 2.729905e-03
R0_rect: 9.999239e-01 9.83776e-03 -7.445048e-03 -9.869795e-03 9.999421e-01 -4.278459e-03 7.402527e-03 4.351614e-03 9.999631e-01
Tr_velo_to_cam: 7.533745e-03 -9.999714e-01 -6.16602e-04 -4.069766e-03 1.480249e-02 7.280733e-04 -9.998902e-01 -7.631618e-02 9.998621e-01 7.52379e-03 1.480755e-02 -2.717806e-01
";
    plpp::kitti::parse_object_calib("bench", text).expect("valid calibration")
}

fn bench(c: &mut Criterion) {
    let calib = object_calib();
    let (w, h) = (1242, 375);
    // Every pixel has a depth (the worst case), 2 to 80 m.
    let data = (0..w * h).map(|i| 2.0 + (i % 7800) as f32 * 0.01).collect();
    let depth = DepthMap::from_vec(w, h, data).expect("size matches");
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("pool");
    c.bench_function("depth_to_cloud 1242x375 lidar frame, 1 core", |b| {
        pool.install(|| b.iter(|| depth_to_cloud(&depth, &calib, Frame::Lidar, 80.0)))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
