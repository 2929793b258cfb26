//! BVH parser: the committed CMU file, hand-computed rotations and forward kinematics, and one
//! error per kind of malformed input.

use geometry::bvh::*;
use glam::{Mat3, Vec3};
use std::path::Path;

const CMU_01_01: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../data/assets/cmu/01_01.bvh");

fn assert_vec_close(a: Vec3, b: Vec3, tol: f32) {
    assert!((a - b).abs().max_element() <= tol, "{a} != {b} (tolerance {tol})");
}

/// Compares a glam matrix with a row-major array `m[row][col]`.
fn assert_mat_close(a: Mat3, m: [[f64; 3]; 3], tol: f32) {
    for (r, row) in m.iter().enumerate() {
        for (c, &v) in row.iter().enumerate() {
            let got = a.col(c)[r];
            assert!((got - v as f32).abs() <= tol, "entry ({r},{c}): {got} != {v}\n{a}");
        }
    }
}

fn matmul(a: [[f64; 3]; 3], b: [[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let mut m = [[0.0; 3]; 3];
    for (r, row) in m.iter_mut().enumerate() {
        for (c, v) in row.iter_mut().enumerate() {
            *v = (0..3).map(|k| a[r][k] * b[k][c]).sum();
        }
    }
    m
}

/// Right-handed rotations about x, y, z by `deg` degrees, written out row by row.
fn rx(deg: f64) -> [[f64; 3]; 3] {
    let (s, c) = deg.to_radians().sin_cos();
    [[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]]
}
fn ry(deg: f64) -> [[f64; 3]; 3] {
    let (s, c) = deg.to_radians().sin_cos();
    [[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]]
}
fn rz(deg: f64) -> [[f64; 3]; 3] {
    let (s, c) = deg.to_radians().sin_cos();
    [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
}

/// A single-joint file with the given channel list and one frame of values.
fn one_joint(channels: &str, values: &str) -> Bvh {
    let n = channels.split_whitespace().count();
    let text = format!(
        "HIERARCHY\nROOT A\n{{\n  OFFSET 0 0 0\n  CHANNELS {n} {channels}\n  End Site\n  {{\n    OFFSET 0 1 0\n  }}\n}}\n\
         MOTION\nFrames: 1\nFrame Time: 0.1\n{values}\n"
    );
    Bvh::parse(&text, Path::new("hand.bvh")).expect("hand-written file parses")
}

#[test]
fn cmu_01_01_header_and_first_frame() {
    let bvh = Bvh::read(Path::new(CMU_01_01)).expect("read 01_01.bvh");
    assert_eq!(bvh.joints.len(), 31);
    assert_eq!(bvh.num_frames(), 2752);
    assert!((bvh.fps() - 120.0).abs() < 0.01, "fps {}", bvh.fps());
    assert!((bvh.frame_time - 0.0083333).abs() < 1e-7);
    // 6 root channels + 30 joints with 3 rotations each.
    assert_eq!(bvh.num_channels, 96);
    assert_eq!(bvh.frames.len(), 2752 * 96);

    let root = &bvh.joints[0];
    assert_eq!(root.name, "Hips");
    assert_eq!(root.parent, None);
    use Channel::*;
    assert_eq!(root.channels, [Xposition, Yposition, Zposition, Zrotation, Yrotation, Xrotation]);
    assert_eq!(root.channel_start, 0);
    assert_eq!(bvh.joint_index("Hips"), Some(0));
    assert_eq!(bvh.joint_index("NoSuchJoint"), None);

    // First frame line: "9.3722 17.8693 -17.3198 0 0 0 ...".
    assert_eq!(bvh.root_translation(0), Vec3::new(9.3722, 17.8693, -17.3198));
    assert_eq!(&bvh.frame(0)[..4], &[9.3722, 17.8693, -17.3198, 0.0]);
    // Last frame line starts "8.8787 17.8124 38.5426 -186.9220 -159.6640 ...".
    assert_vec_close(bvh.root_translation(2751), Vec3::new(8.8787, 17.8124, 38.5426), 0.0);
    assert_eq!(bvh.frame(2751)[3], -186.922);
}

#[test]
fn cmu_01_01_hierarchy() {
    let bvh = Bvh::read(Path::new(CMU_01_01)).unwrap();
    let i = |name: &str| bvh.joint_index(name).unwrap_or_else(|| panic!("no joint {name}"));
    // Depth-first file order: the first child of Hips is LHipJoint, then its leg chain.
    assert_eq!(bvh.joints[1].name, "LHipJoint");
    assert_eq!(bvh.joints[0].children, [i("LHipJoint"), i("RHipJoint"), i("LowerBack")]);
    assert_eq!(bvh.joints[i("LeftUpLeg")].parent, Some(i("LHipJoint")));
    assert_eq!(bvh.joints[i("LeftUpLeg")].offset, Vec3::new(1.36306, -1.79463, 0.83929));
    assert_eq!(bvh.joints[i("LeftToeBase")].end_site, Some(Vec3::new(0.0, 0.0, 1.18966)));
    assert_eq!(bvh.joints[i("LeftUpLeg")].end_site, None);
    // Every non-root joint has Zrotation Yrotation Xrotation, packed after its predecessor's.
    let mut start = 0;
    for (j, joint) in bvh.joints.iter().enumerate() {
        assert_eq!(joint.channel_start, start, "{}", joint.name);
        start += joint.channels.len();
        if j > 0 {
            assert_eq!(joint.channels, [Channel::Zrotation, Channel::Yrotation, Channel::Xrotation]);
            assert!(joint.parent.unwrap() < j);
        }
    }
    assert_eq!(start, bvh.num_channels);
    let leaves = bvh.joints.iter().filter(|j| j.children.is_empty()).count();
    let end_sites = bvh.joints.iter().filter(|j| j.end_site.is_some()).count();
    assert_eq!(leaves, end_sites);
}

#[test]
fn cmu_01_01_forward_kinematics_keeps_bone_lengths() {
    let bvh = Bvh::read(Path::new(CMU_01_01)).unwrap();
    for f in [0, 1000, 2751] {
        let x = bvh.joint_positions(f);
        let g = bvh.global_rotations(f);
        assert_eq!(x.len(), 31);
        // The root offset is zero, so the root sits at the translation.
        assert_vec_close(x[0], bvh.root_translation(f), 1e-5);
        for (j, joint) in bvh.joints.iter().enumerate().skip(1) {
            let p = joint.parent.unwrap();
            let bone = (x[j] - x[p]).length();
            assert!((bone - joint.offset.length()).abs() < 1e-4, "frame {f} joint {}", joint.name);
            assert!((g[j].determinant() - 1.0).abs() < 1e-4);
            assert!((g[j] * g[j].transpose()).abs_diff_eq(Mat3::IDENTITY, 1e-4));
        }
    }
}

#[test]
fn local_rotation_single_axes() {
    // Z 90: x axis to y axis.
    let b = one_joint("Zrotation Yrotation Xrotation", "90 0 0");
    assert_vec_close(b.local_rotation(0, 0) * Vec3::X, Vec3::Y, 1e-6);
    assert_mat_close(b.local_rotation(0, 0), rz(90.0), 1e-6);
    // X 90: y axis to z axis.
    let b = one_joint("Zrotation Yrotation Xrotation", "0 0 90");
    assert_vec_close(b.local_rotation(0, 0) * Vec3::Y, Vec3::Z, 1e-6);
    // Y 90: z axis to x axis.
    let b = one_joint("Zrotation Yrotation Xrotation", "0 90 0");
    assert_vec_close(b.local_rotation(0, 0) * Vec3::Z, Vec3::X, 1e-6);
    // Position channels do not rotate; absent ones read as zero.
    let b = one_joint("Yposition Xrotation", "7 90");
    assert_vec_close(b.local_rotation(0, 0) * Vec3::Y, Vec3::Z, 1e-6);
    assert_eq!(b.root_translation(0), Vec3::new(0.0, 7.0, 0.0));
}

#[test]
fn local_rotation_composes_in_listed_order() {
    let b = one_joint("Zrotation Yrotation Xrotation", "30 45 60");
    let expected = matmul(matmul(rz(30.0), ry(45.0)), rx(60.0));
    assert_mat_close(b.local_rotation(0, 0), expected, 1e-6);
    // A concrete entry by hand: (Rz Ry Rx)[2][0] = -sin(45°).
    assert!((b.local_rotation(0, 0).col(0).z + 0.5f32.sqrt()).abs() < 1e-6);

    // The other order gives the other product (and a different matrix).
    let b = one_joint("Xrotation Yrotation Zrotation", "60 45 30");
    let other = matmul(matmul(rx(60.0), ry(45.0)), rz(30.0));
    assert_mat_close(b.local_rotation(0, 0), other, 1e-6);
    let differ =
        (0..3).flat_map(|r| (0..3).map(move |c| (r, c))).any(|(r, c)| (other[r][c] - expected[r][c]).abs() > 0.1);
    assert!(differ, "Rz·Ry·Rx and Rx·Ry·Rz should differ");
}

const CHAIN: &str = "\
HIERARCHY
ROOT A
{
  OFFSET 1 2 3
  CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation
  JOINT B
  {
    OFFSET 0 2 0
    CHANNELS 3 Zrotation Yrotation Xrotation
    JOINT C
    {
      OFFSET 0 0 3
      CHANNELS 3 Zrotation Yrotation Xrotation
      End Site
      {
        OFFSET 1 0 0
      }
    }
  }
}
MOTION
Frames: 3
Frame Time: 0.04
10 20 30 90 0 0 0 0 90 0 0 0
0 0 0 0 90 0 90 0 0 45 0 0
5 5 5 0 0 0 0 0 0 0 0 0
";

#[test]
fn joint_positions_three_joint_chain() {
    let b = Bvh::parse(CHAIN, Path::new("chain.bvh")).unwrap();
    assert_eq!(b.num_frames(), 3);
    assert_eq!(b.num_channels, 12);
    assert!((b.fps() - 25.0).abs() < 1e-4);
    assert_eq!(b.joints[1].channel_start, 6);
    assert_eq!(b.joints[2].channel_start, 9);
    assert_eq!(b.joints[0].children, [1]);
    assert_eq!(b.joints[1].children, [2]);
    assert_eq!(b.joints[2].parent, Some(1));
    assert_eq!(b.joints[2].end_site, Some(Vec3::X));

    // Frame 0: root at (1,2,3)+(10,20,30); Rz90 sends B's (0,2,0) to (-2,0,0);
    // G_B = Rz90·Rx90 sends C's (0,0,3) to Rz90·(0,-3,0) = (3,0,0).
    let x = b.joint_positions(0);
    assert_vec_close(x[0], Vec3::new(11.0, 22.0, 33.0), 1e-4);
    assert_vec_close(x[1], Vec3::new(9.0, 22.0, 33.0), 1e-4);
    assert_vec_close(x[2], Vec3::new(12.0, 22.0, 33.0), 1e-4);
    let g = b.global_rotations(0);
    assert_vec_close(g[2] * Vec3::Z, Vec3::X, 1e-6);

    // Frame 1: Ry90 at the root sends (0,2,0) to itself; G_B = Ry90·Rz90 sends (0,0,3) to (3,0,0).
    // C's own rotation (Z 45) moves nothing of the joints.
    let x = b.joint_positions(1);
    assert_vec_close(x[0], Vec3::new(1.0, 2.0, 3.0), 1e-4);
    assert_vec_close(x[1], Vec3::new(1.0, 4.0, 3.0), 1e-4);
    assert_vec_close(x[2], Vec3::new(4.0, 4.0, 3.0), 1e-4);
    let g = b.global_rotations(1);
    assert_mat_close(g[2], matmul(matmul(ry(90.0), rz(90.0)), rz(45.0)), 1e-6);

    // Frame 2: no rotation, offsets add up.
    let x = b.joint_positions(2);
    assert_vec_close(x[0], Vec3::new(6.0, 7.0, 8.0), 1e-4);
    assert_vec_close(x[1], Vec3::new(6.0, 9.0, 8.0), 1e-4);
    assert_vec_close(x[2], Vec3::new(6.0, 9.0, 11.0), 1e-4);
}

#[test]
fn trailing_blank_lines_and_crlf_are_accepted() {
    let text = CHAIN.replace('\n', "\r\n") + "\r\n\r\n   \n";
    let b = Bvh::parse(&text, Path::new("crlf.bvh")).unwrap();
    assert_eq!(b.num_frames(), 3);
    assert_eq!(b.root_translation(2), Vec3::splat(5.0));
}

// ---- malformed input ----

/// A valid two-joint file; line numbers below refer to it (1-based).
const BASE: [&str; 20] = [
    "HIERARCHY",                                                                // 1
    "ROOT Hips",                                                                // 2
    "{",                                                                        // 3
    "  OFFSET 0 0 0",                                                           // 4
    "  CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation", // 5
    "  JOINT Spine",                                                            // 6
    "  {",                                                                      // 7
    "    OFFSET 0 1 0",                                                         // 8
    "    CHANNELS 3 Zrotation Yrotation Xrotation",                             // 9
    "    End Site",                                                             // 10
    "    {",                                                                    // 11
    "      OFFSET 0 1 0",                                                       // 12
    "    }",                                                                    // 13
    "  }",                                                                      // 14
    "}",                                                                        // 15
    "MOTION",                                                                   // 16
    "Frames: 2",                                                                // 17
    "Frame Time: 0.5",                                                          // 18
    "1 2 3 0 0 0 0 0 0",                                                        // 19
    "4 5 6 0 0 0 0 0 0",                                                        // 20
];

fn base() -> Vec<String> {
    BASE.iter().map(|s| s.to_string()).collect()
}

/// `BASE` with line `n` (1-based) replaced.
fn with_line(n: usize, text: &str) -> String {
    let mut lines = base();
    lines[n - 1] = text.to_string();
    lines.join("\n") + "\n"
}

/// The first `n` lines of `BASE`.
fn first_lines(n: usize) -> String {
    BASE[..n].join("\n") + "\n"
}

/// Parses text expected to be malformed; returns the message, checked to name the file and line.
fn error_at(text: &str, line: usize) -> String {
    match Bvh::parse(text, Path::new("dir/bad.bvh")) {
        Ok(_) => panic!("expected an error for:\n{text}"),
        Err(e) => {
            let msg = e.to_string();
            assert!(msg.contains(&format!("bad.bvh:{line}:")), "expected line {line} in: {msg}");
            msg
        }
    }
}

fn assert_contains(msg: &str, parts: &[&str]) {
    for p in parts {
        assert!(msg.contains(p), "'{p}' not in: {msg}");
    }
}

#[test]
fn base_file_is_valid() {
    let b = Bvh::parse(&(BASE.join("\n") + "\n"), Path::new("base.bvh")).unwrap();
    assert_eq!(b.joints.len(), 2);
    assert_eq!(b.num_frames(), 2);
    assert_eq!(b.root_translation(1), Vec3::new(4.0, 5.0, 6.0));
    // Without a final newline too.
    assert!(Bvh::parse(&BASE.join("\n"), Path::new("base.bvh")).is_ok());
}

#[test]
fn error_truncated_inside_hierarchy() {
    let msg = error_at(&first_lines(9), 9);
    assert_contains(&msg, &["end of file", "Spine", "line 6"]);
    // Cut in the middle of an OFFSET.
    let msg = error_at(&(BASE[..7].join("\n") + "\n    OFFSET 0 1"), 8);
    assert_contains(&msg, &["end of file", "OFFSET z"]);
    // Cut inside a CHANNELS list.
    let msg = error_at(&(BASE[..8].join("\n") + "\n    CHANNELS 3 Zrotation"), 9);
    assert_contains(&msg, &["end of file", "channel name"]);
}

#[test]
fn error_missing_motion() {
    let msg = error_at(&first_lines(15), 15);
    assert_contains(&msg, &["missing MOTION"]);
    let msg = error_at(&with_line(16, "MOTON"), 16);
    assert_contains(&msg, &["expected MOTION", "MOTON"]);
}

#[test]
fn error_truncated_motion_header() {
    let msg = error_at(&first_lines(16), 16);
    assert_contains(&msg, &["end of file", "Frames:"]);
    let msg = error_at(&first_lines(17), 17);
    assert_contains(&msg, &["end of file", "Frame"]);
}

#[test]
fn error_fewer_frames_than_declared() {
    // Header says 2, one data line.
    let msg = error_at(&first_lines(19), 17);
    assert_contains(&msg, &["declares 2 frames", "only 1 frame lines"]);
    // Header says 5, two data lines.
    let msg = error_at(&with_line(17, "Frames: 5"), 17);
    assert_contains(&msg, &["declares 5 frames", "only 2 frame lines"]);
    // No data at all.
    let msg = error_at(&first_lines(18), 17);
    assert_contains(&msg, &["only 0 frame lines"]);
}

#[test]
fn error_more_frames_than_declared() {
    let msg = error_at(&with_line(17, "Frames: 1"), 20);
    assert_contains(&msg, &["more frame lines", "1 declared", "line 17"]);
    // An extra row after blank lines still counts.
    let text = BASE.join("\n") + "\n\n\n7 8 9 0 0 0 0 0 0\n";
    let msg = error_at(&text, 23);
    assert_contains(&msg, &["more frame lines", "2 declared"]);
}

#[test]
fn error_unknown_channel() {
    let msg = error_at(&with_line(9, "    CHANNELS 3 Zrotation Qrotation Xrotation"), 9);
    assert_contains(&msg, &["unknown channel", "Qrotation"]);
    // Channel names are case-sensitive.
    let msg = error_at(&with_line(5, "  CHANNELS 6 Xposition Yposition Zposition zrotation Yrotation Xrotation"), 5);
    assert_contains(&msg, &["unknown channel", "zrotation"]);
}

#[test]
fn error_channel_count_mismatch() {
    // Fewer names than the count: JOINT on line 6 comes too early; reported at the CHANNELS line.
    let msg = error_at(&with_line(5, "  CHANNELS 7 Xposition Yposition Zposition Zrotation Yrotation Xrotation"), 5);
    assert_contains(&msg, &["CHANNELS declares 7 channels but lists 6"]);
    // More names than the count.
    let msg = error_at(&with_line(9, "    CHANNELS 2 Zrotation Yrotation Xrotation"), 9);
    assert_contains(&msg, &["CHANNELS declares 2 channels but lists 3"]);
    // A count that is not a number.
    let msg = error_at(&with_line(9, "    CHANNELS three Zrotation Yrotation Xrotation"), 9);
    assert_contains(&msg, &["CHANNELS count", "three"]);
    // The same channel twice.
    let msg = error_at(&with_line(9, "    CHANNELS 3 Zrotation Zrotation Xrotation"), 9);
    assert_contains(&msg, &["Zrotation listed twice"]);
}

#[test]
fn error_wrong_value_count_in_frame_line() {
    let msg = error_at(&with_line(20, "4 5 6 0 0 0 0 0"), 20);
    assert_contains(&msg, &["frame 2", "expected 9 values, got 8"]);
    let msg = error_at(&with_line(19, "1 2 3 0 0 0 0 0 0 0"), 19);
    assert_contains(&msg, &["frame 1", "expected 9 values, got 10"]);
}

#[test]
fn error_non_numeric_values() {
    let msg = error_at(&with_line(20, "4 5 six 0 0 0 0 0 0"), 20);
    assert_contains(&msg, &["frame 2", "value 3", "'six'"]);
    let msg = error_at(&with_line(19, "1 2 3 NaN 0 0 0 0 0"), 19);
    assert_contains(&msg, &["not a finite number"]);
    let msg = error_at(&with_line(8, "    OFFSET 0 x 0"), 8);
    assert_contains(&msg, &["OFFSET y", "'x'"]);
    let msg = error_at(&with_line(17, "Frames: many"), 17);
    assert_contains(&msg, &["frame count", "many"]);
    let msg = error_at(&with_line(17, "Frames: -2"), 17);
    assert_contains(&msg, &["frame count", "-2"]);
    let msg = error_at(&with_line(18, "Frame Time: fast"), 18);
    assert_contains(&msg, &["frame time", "fast"]);
}

#[test]
fn error_frame_time_not_positive() {
    let msg = error_at(&with_line(18, "Frame Time: 0"), 18);
    assert_contains(&msg, &["frame time must be positive"]);
    let msg = error_at(&with_line(18, "Frame Time: -0.01"), 18);
    assert_contains(&msg, &["frame time must be positive", "-0.01"]);
    let msg = error_at(&with_line(18, "Frame Time: 0.5 0.5"), 18);
    assert_contains(&msg, &["after the frame time"]);
}

#[test]
fn error_values_no_capture_holds() {
    // Finite but meaningless: named by frame, joint and channel, at the row's line.
    let msg = error_at(&with_line(20, "4 5 6 0 0 0 0 2e5 0"), 20);
    assert_contains(&msg, &["frame 2", "joint 'Spine'", "Yrotation", "200000", "beyond ±100000"]);
    let msg = error_at(&with_line(19, "1 -3e7 3 0 0 0 0 0 0"), 19);
    assert_contains(&msg, &["frame 1", "joint 'Hips'", "Yposition", "beyond ±10000000"]);
    let msg = error_at(&with_line(18, "Frame Time: 3600"), 18);
    assert_contains(&msg, &["frame time 3600 s is above 10 s"]);
    // At the limits (a root unwrapped over many turns, 9 km away) the file is read.
    let ok = with_line(20, "4 9e6 6 -1e5 0 0 0 99999 0").replace("Frame Time: 0.5", "Frame Time: 10");
    let bvh = Bvh::parse(&ok, Path::new("ok.bvh")).expect("values at the limits parse");
    assert_eq!(bvh.frame(1)[3], -1e5);
}

#[test]
fn error_unbalanced_braces() {
    // A '}' too many after the root.
    let mut lines = base();
    lines.insert(15, "}".into());
    let msg = error_at(&(lines.join("\n") + "\n"), 16);
    assert_contains(&msg, &["unbalanced braces", "'}'"]);
    // A '}' missing: MOTION arrives with the root still open.
    let msg = error_at(&with_line(15, ""), 16);
    assert_contains(&msg, &["unbalanced braces", "MOTION", "'Hips'", "line 2"]);
    // A stray '{'.
    let msg = error_at(&with_line(8, "    { OFFSET 0 1 0"), 8);
    assert_contains(&msg, &["unbalanced braces", "'{'"]);
    // A joint without its '{'.
    let msg = error_at(&with_line(7, ""), 8);
    assert_contains(&msg, &["expected '{'", "OFFSET"]);
    // End Site without its closing brace swallows the joint's.
    let msg = error_at(&with_line(13, ""), 16);
    assert_contains(&msg, &["unbalanced braces", "MOTION", "'Hips'"]);
}

#[test]
fn error_other_structure() {
    let msg = error_at("", 1);
    assert_contains(&msg, &["end of file", "HIERARCHY"]);
    let msg = error_at(&with_line(1, "HIERARCHIE"), 1);
    assert_contains(&msg, &["expected 'HIERARCHY'", "HIERARCHIE"]);
    let msg = error_at(&with_line(6, "  JOINT Hips"), 6);
    assert_contains(&msg, &["duplicate joint name 'Hips'", "line 2"]);
    let msg = error_at(&with_line(8, "    OFFSAT 0 1 0"), 8);
    assert_contains(&msg, &["unexpected 'OFFSAT'"]);
    let msg = error_at(&with_line(8, ""), 14);
    assert_contains(&msg, &["'Spine' has no OFFSET"]);
    let msg = error_at(&with_line(10, "    End Sight"), 10);
    assert_contains(&msg, &["expected 'Site'", "Sight"]);
    let mut lines = base();
    lines.insert(15, "ROOT Other { OFFSET 0 0 0 }".into());
    let msg = error_at(&(lines.join("\n") + "\n"), 16);
    assert_contains(&msg, &["second ROOT"]);
}

#[test]
fn no_panic_on_any_truncation_or_token_damage() {
    let text = BASE.join("\n") + "\n";
    for cut in 0..text.len() {
        if let Err(e) = Bvh::parse(&text[..cut], Path::new("cut.bvh")) {
            assert!(e.to_string().contains("cut.bvh:"), "{e}");
        }
    }
    // Replace each token in turn by junk, by a brace and by a huge count.
    let tokens: Vec<&str> = text.split_whitespace().collect();
    for k in 0..tokens.len() {
        for junk in ["junk", "{", "}", "18446744073709551615", "-1", "End"] {
            let mut damaged: Vec<&str> = tokens.clone();
            damaged[k] = junk;
            let _ = Bvh::parse(&damaged.join(" "), Path::new("junk.bvh"));
        }
    }
}

#[test]
fn error_missing_file_names_the_path() {
    let path = Path::new("/nonexistent/twolayer/missing_take.bvh");
    let msg = Bvh::read(path).unwrap_err().to_string();
    assert!(msg.contains("missing_take.bvh"), "{msg}");
}

#[test]
fn error_on_cmu_file_with_wrong_count_names_it() {
    // The real file with its header count changed: the error names the file and header line.
    let text = std::fs::read_to_string(CMU_01_01).unwrap().replacen("Frames: 2752", "Frames: 2753", 1);
    let msg = Bvh::parse(&text, Path::new("01_01.bvh")).unwrap_err().to_string();
    assert_contains(&msg, &["01_01.bvh:186:", "declares 2753 frames", "only 2752"]);
}
