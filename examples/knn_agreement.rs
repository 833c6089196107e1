//! How often the image-window k-NN equals the exact k-d tree k-NN on the
//! reference frames (full resolution, whole region, no band).
//! Run: `cargo run --release --example knn_agreement`.

use plpp::depth::DepthMap;
use plpp::gdc::{graph, select, GdcOptions};
use plpp::kitti::read_object_calib;

fn main() {
    let dir = std::path::Path::new("../shared/reference/psmnet_depth");
    let Ok(files) = plpp::protocol::depth_maps(dir) else {
        println!("SKIPPED: {} not found", dir.display());
        return;
    };
    for (hr, hc) in [(1, 3), (2, 5), (3, 7)] {
        let (mut same_rows, mut rows, mut shared, mut total) = (0usize, 0usize, 0usize, 0usize);
        for f in files.iter().step_by(3) {
            let id = f.file_stem().and_then(|s| s.to_str()).unwrap_or_default();
            let depth = DepthMap::read(f).expect("depth map");
            let calib =
                read_object_calib(format!("../shared/kitti/odometry/calib/{id}.txt").as_ref())
                    .expect("calib");
            let none = DepthMap::zeros(depth.width, depth.height);
            let opts = GdcOptions {
                band: None,
                voxel: None,
                ..GdcOptions::default()
            };
            let nodes = select::select_nodes(&depth, &none, &calib, &opts);
            let mut node_of_pixel = vec![u32::MAX; depth.data.len()];
            for &(p, n) in &nodes.members {
                node_of_pixel[p as usize] = n;
            }
            let exact = graph::knn_graph(&nodes.xyz, 10);
            let approx = graph::image_window_graph(
                &node_of_pixel,
                depth.width,
                &nodes.pixel,
                &nodes.xyz,
                10,
                hr,
                hc,
            );
            for i in 0..nodes.len() {
                let a: Vec<usize> = exact.row(i).collect();
                let b: Vec<usize> = approx.row(i).collect();
                let common = a.iter().filter(|j| b.contains(j)).count();
                shared += common;
                total += a.len();
                same_rows += usize::from(common == a.len());
                rows += 1;
            }
        }
        println!(
            "window {}x{}: {:.1}% of points have exactly the true 10 neighbours, {:.2}% of all neighbour slots agree ({rows} points)",
            2 * hr + 1,
            2 * hc + 1,
            100.0 * same_rows as f64 / rows as f64,
            100.0 * shared as f64 / total as f64
        );
    }
}
