//! The checked-in URDF is the generator's output, parses with a standard URDF parser
//! (`urdf-rs`), and its forward kinematics is the model's.

use control_core::lwr::{urdf, LwrModel, N_JOINTS, POSITION_LIMITS_DEG};
use nalgebra::{Isometry3, Translation3, Unit, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const CHECKED_IN: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/urdf/lwr4plus.urdf");

#[test]
fn the_checked_in_urdf_is_the_generators() {
    let generated = urdf::urdf();
    if std::env::var_os("UPDATE_URDF").is_some() {
        std::fs::write(CHECKED_IN, &generated).expect("write the URDF");
    }
    let file = std::fs::read_to_string(CHECKED_IN).expect("urdf/lwr4plus.urdf exists");
    assert!(
        file == generated,
        "urdf/lwr4plus.urdf differs from control_core::lwr::urdf(); \
         UPDATE_URDF=1 cargo test -p control-core --test urdf rewrites it"
    );
}

fn origin(o: &urdf_rs::Pose) -> Isometry3<f64> {
    let [x, y, z] = *o.xyz;
    let [r, p, yaw] = *o.rpy;
    Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_euler_angles(r, p, yaw),
    )
}

/// Forward kinematics of the parsed URDF from its root to `tip`, joint values by name.
fn urdf_fk(robot: &urdf_rs::Robot, tip: &str, q: &[f64; N_JOINTS]) -> Isometry3<f64> {
    let mut chain = Vec::new();
    let mut link = tip.to_owned();
    while let Some(joint) = robot.joints.iter().find(|j| j.child.link == link) {
        chain.push(joint);
        link = joint.parent.link.clone();
    }
    assert_eq!(link, urdf::BASE_LINK, "the chain ends at the base link");
    chain.reverse();
    let mut t = Isometry3::identity();
    for joint in chain {
        t *= origin(&joint.origin);
        if let urdf_rs::JointType::Revolute = joint.joint_type {
            let i = (0..N_JOINTS)
                .find(|&i| urdf::joint_name(i) == joint.name)
                .expect("a known joint");
            let [ax, ay, az] = *joint.axis.xyz;
            let axis = Unit::new_normalize(Vector3::new(ax, ay, az));
            t *= UnitQuaternion::from_axis_angle(&axis, q[i]);
        }
    }
    t
}

#[test]
fn the_urdf_parses_and_its_fk_is_the_models_within_1e_9_m() {
    let robot = urdf_rs::read_from_string(&std::fs::read_to_string(CHECKED_IN).unwrap())
        .expect("urdf-rs parses the URDF");
    let revolute: Vec<_> = robot
        .joints
        .iter()
        .filter(|j| matches!(j.joint_type, urdf_rs::JointType::Revolute))
        .collect();
    assert_eq!(revolute.len(), N_JOINTS);
    for (i, j) in revolute.iter().enumerate() {
        assert_eq!(j.name, urdf::joint_name(i));
        let limit = POSITION_LIMITS_DEG[i].to_radians();
        assert!((j.limit.upper - limit).abs() < 1e-15 && (j.limit.lower + limit).abs() < 1e-15);
    }
    let model = LwrModel::default();
    let mut rng = ChaCha8Rng::seed_from_u64(17);
    let (mut worst_p, mut worst_r) = (0.0_f64, 0.0_f64);
    for _ in 0..1000 {
        let q: [f64; N_JOINTS] = std::array::from_fn(|i| {
            let l = POSITION_LIMITS_DEG[i].to_radians();
            rng.random_range(-l..=l)
        });
        let want = model.fk(&q).unwrap();
        let got = urdf_fk(&robot, urdf::FLANGE_LINK, &q);
        worst_p = worst_p.max((want.translation.vector - got.translation.vector).norm());
        worst_r = worst_r.max(want.rotation.angle_to(&got.rotation));
    }
    println!("URDF FK against the model over 1000 configurations: {worst_p:e} m, {worst_r:e} rad");
    assert!(worst_p < 1e-9, "position differs by {worst_p:e} m");
    assert!(worst_r < 1e-9, "rotation differs by {worst_r:e} rad");
}

#[test]
fn link_transforms_follow_the_urdf_link_by_link_and_compose_to_the_models_fk() {
    let robot = urdf_rs::read_from_string(&std::fs::read_to_string(CHECKED_IN).unwrap()).unwrap();
    let model = LwrModel::default();
    let mut rng = ChaCha8Rng::seed_from_u64(18);
    for _ in 0..200 {
        let q: [f64; N_JOINTS] = std::array::from_fn(|i| {
            let l = POSITION_LIMITS_DEG[i].to_radians();
            rng.random_range(-l..=l)
        });
        let chain = urdf::link_transforms(&q);
        assert_eq!(chain.len(), N_JOINTS + 1);
        assert_eq!(chain[0].parent, urdf::BASE_LINK);
        assert_eq!(chain[N_JOINTS].child, urdf::FLANGE_LINK);
        let mut pose = Isometry3::identity();
        for (k, t) in chain.iter().enumerate() {
            if k > 0 {
                assert_eq!(t.parent, chain[k - 1].child, "the chain is a path");
            }
            pose *= t.pose;
            let want = urdf_fk(&robot, &t.child, &q);
            assert!((want.translation.vector - pose.translation.vector).norm() < 1e-12);
            assert!(want.rotation.angle_to(&pose.rotation) < 1e-12);
        }
        let fk = model.fk(&q).unwrap();
        assert!((fk.translation.vector - pose.translation.vector).norm() < 1e-12);
    }
}
