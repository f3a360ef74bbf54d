use bodyreshape_core::model::{BodyModel, DEFAULT_MODEL_FILE};
use bodyreshape_core::render;
use bodyreshape_core::trackfile::Track;
fn main() {
    let a: Vec<String> = std::env::args().collect();
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let model = BodyModel::load(&root.join(DEFAULT_MODEL_FILE)).unwrap();
    let fit = Track::read(std::path::Path::new(&a[1]), None).unwrap();
    let truth = Track::read(std::path::Path::new(&a[2]), None).unwrap();
    let frame: i64 = a[3].parse().unwrap();
    let f = fit.frame(frame).unwrap();
    let t = truth.frame(frame).unwrap();
    let sf = render::silhouette(&model, &f.pose, &fit.shape, &fit.views[0]);
    let st = render::silhouette(&model, &t.pose, &truth.shape, &truth.views[0]);
    let [w, h] = fit.views[0].image_size();
    let mut out = Vec::new();
    for i in 0..(w * h) as usize { out.extend([sf[i], st[i], 0u8]); }
    // joints
    let jf = model.pose(&f.pose, &fit.shape).joints; let jt = model.pose(&t.pose, &truth.shape).joints;
    for (j, (a, b)) in jf.iter().zip(&jt).enumerate() {
        let pa = fit.views[0].project(*a); let pb = truth.views[0].project(*b);
        println!("{:10} fit {:6.1} {:6.1}  truth {:6.1} {:6.1}", bodyreshape_core::model::JOINT_NAMES[j], pa[0], pa[1], pb[0], pb[1]);
    }
    println!("fit pose {:?}\ntruth pose {:?}", f.pose.0.iter().map(|v| (v*100.0).round()/100.0).collect::<Vec<_>>(), t.pose.0.iter().map(|v| (v*100.0).round()/100.0).collect::<Vec<_>>());
    std::fs::write(&a[4], out).unwrap();
    println!("{w} {h}");
}
