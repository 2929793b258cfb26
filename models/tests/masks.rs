//! Conditioning masks from the real MakeHuman body: non-empty for every pose parameter, local
//! (hand and finger parameters never reach the feet), the face mask covers the head only.

mod common;

use common::{MASK_RASTER, PAPER, SMALL, TINY, body, body_mapping, config};
use geometry::uv::NO_FACE;
use models::masks::{ConditioningMasks, MaskConfig};

const R: usize = 512;

/// Texels (of a 512 raster) of the triangles that use a vertex *of* `joints`: summed skinning
/// weight on them above ½.
fn texels_of(joints: &[&str]) -> Vec<bool> {
    let b = body();
    let idx: Vec<usize> = joints.iter().map(|n| b.rig.index(n).unwrap()).collect();
    let m = body_mapping(R);
    m.raster
        .texel_face
        .iter()
        .map(|&f| {
            f != NO_FACE
                && m.faces[f as usize].iter().any(|&v| {
                    b.weights.of(v as usize).filter(|(j, _)| idx.contains(j)).map(|(_, w)| w).sum::<f32>() > 0.5
                })
        })
        .collect()
}

/// Texels of `texels` that fall in an "on" cell of a `g × g` mask.
fn overlap(mask: &[f32], g: usize, texels: &[bool]) -> usize {
    let c = R / g;
    (0..R * R).filter(|&i| texels[i] && mask[(i / R / c) * g + (i % R) / c] > 0.0).count()
}

fn masks_for(grid: usize, mc: &MaskConfig) -> ConditioningMasks {
    let b = body();
    ConditioningMasks::from_skinning(&body_mapping(MASK_RASTER), &b.weights, &b.rig, 90, 60, grid, mc).unwrap()
}

#[test]
fn every_pose_parameter_has_a_local_nonempty_mask() {
    let b = body();
    let feet = texels_of(&["LeftFoot", "LeftToeBase", "RightFoot", "RightToeBase"]);
    let n_feet = feet.iter().filter(|&&t| t).count();
    let hands = [
        "LeftHand",
        "LThumb",
        "LeftFingerBase",
        "LeftHandFinger1",
        "RightHand",
        "RThumb",
        "RightFingerBase",
        "RightHandFinger1",
    ];
    for text in [TINY, SMALL, PAPER] {
        let cfg = config(text);
        let g = cfg.grid_size;
        let m = masks_for(g, &cfg.masks);
        assert_eq!(m.pose.len(), 90 * g * g);
        let mut sizes = Vec::new();
        for p in 0..90 {
            let mask = m.pose_mask(p);
            assert!(mask.iter().all(|&x| x == 0.0 || x == 1.0), "masks are binary");
            let n = mask.iter().filter(|&&x| x > 0.0).count();
            assert!(n > 0, "grid {g}: pose parameter {p} ({}) has an empty mask", b.rig.names[1 + p / 3]);
            assert!(n < g * g / 4, "grid {g}: pose parameter {p} covers {n} of {} cells: not local", g * g);
            sizes.push(n);
        }
        for name in hands {
            let j = b.rig.index(name).unwrap();
            for c in 0..3 {
                let ov = overlap(m.pose_mask(3 * (j - 1) + c), g, &feet);
                assert_eq!(ov, 0, "grid {g}: mask of {name} covers {ov} of the feet's {n_feet} texels");
            }
        }
        // Where the joint acts is inside its mask: most of the left hand's own texels.
        let own = texels_of(&["LeftHand"]);
        let lh = b.rig.index("LeftHand").unwrap();
        let inside = overlap(m.pose_mask(3 * (lh - 1)), g, &own);
        let n_own = own.iter().filter(|&&t| t).count();
        assert!(inside * 2 > n_own, "grid {g}: the LeftHand mask holds {inside} of its {n_own} texels");
        sizes.sort_unstable();
        println!(
            "grid {g}: pose masks cover {}…{} cells (median {}) of {}; hand/finger masks hold 0 of the feet's {n_feet} \
             texels (at {R}²); the LeftHand mask holds {inside} of its {n_own}",
            sizes[0],
            sizes[89],
            sizes[45],
            g * g
        );
    }
}

#[test]
fn face_mask_is_the_head() {
    let cfg = config(PAPER);
    let g = cfg.grid_size;
    let m = masks_for(g, &cfg.masks);
    let face = &m.face[..g * g];
    assert!(m.face.chunks(g * g).all(|c| c == face), "every face parameter shares the head mask");
    let head = texels_of(&["Head"]);
    let extremities = texels_of(&["LeftFoot", "RightFoot", "LeftToeBase", "RightToeBase", "LeftHand", "RightHand"]);
    let body_rest = texels_of(&["Hips", "LeftUpLeg", "RightUpLeg", "LowerBack", "Spine", "LeftArm", "RightArm"]);
    let (n_head, in_head) = (head.iter().filter(|&&t| t).count(), overlap(face, g, &head));
    let (far, near) = (overlap(face, g, &extremities), overlap(face, g, &body_rest));
    let n_rest = body_rest.iter().filter(|&&t| t).count();
    println!(
        "face mask at grid {g}: {in_head} of the head's {n_head} texels; {far} texels of hands and feet; \
         {near} of the {n_rest} texels of hips, thighs, back and arms (UV neighbours of the head island)"
    );
    assert!(in_head * 10 > n_head * 9, "the face mask misses the head");
    assert_eq!(far, 0);
    assert!(near * 1000 < n_rest, "the face mask spills over {near} body texels");
}

#[test]
fn mask_errors_are_clear() {
    let b = body();
    let cfg = config(TINY);
    let map = body_mapping(MASK_RASTER);
    let err = ConditioningMasks::from_skinning(&map, &b.weights, &b.rig, 94, 60, 8, &cfg.masks).unwrap_err();
    assert!(err.to_string().contains("pose_dim is 94"), "{err}");
    let err = ConditioningMasks::from_skinning(&map, &b.weights, &b.rig, 90, 60, 48, &cfg.masks).unwrap_err();
    assert!(err.to_string().contains("not a multiple of the grid size 48"), "{err}");
    let mut mc = cfg.masks.clone();
    mc.face_joints = vec!["Jaw".into()];
    let err = ConditioningMasks::from_skinning(&map, &b.weights, &b.rig, 90, 60, 8, &mc).unwrap_err();
    assert!(err.to_string().contains("face joint 'Jaw'"), "{err}");
}
