//! Biovision hierarchy (BVH) motion files, read by a parser of the project's own: the joint tree
//! with its offsets and channels, the frames of motion, and BVH's own forward kinematics in the
//! file's units (conversion to millimetres happens elsewhere).
//!
//! Every malformed file gives an error naming the file and, where there is one, the line.

use crate::error::{GeometryError, Result};
use crate::io::read_text;
use glam::{DMat3, DVec3, Mat3, Vec3};
use std::path::Path;
use std::str::{Lines, SplitWhitespace};

/// One animated degree of freedom of a joint, as named after `CHANNELS`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Channel {
    Xposition,
    Yposition,
    Zposition,
    Xrotation,
    Yrotation,
    Zrotation,
}

impl Channel {
    /// The channel spelled exactly as in a BVH file (`"Zrotation"`), if it is one.
    pub fn from_name(name: &str) -> Option<Channel> {
        Some(match name {
            "Xposition" => Channel::Xposition,
            "Yposition" => Channel::Yposition,
            "Zposition" => Channel::Zposition,
            "Xrotation" => Channel::Xrotation,
            "Yrotation" => Channel::Yrotation,
            "Zrotation" => Channel::Zrotation,
            _ => return None,
        })
    }

    /// The name as written in a BVH file.
    pub fn name(self) -> &'static str {
        match self {
            Channel::Xposition => "Xposition",
            Channel::Yposition => "Yposition",
            Channel::Zposition => "Zposition",
            Channel::Xrotation => "Xrotation",
            Channel::Yrotation => "Yrotation",
            Channel::Zrotation => "Zrotation",
        }
    }

    pub fn is_rotation(self) -> bool {
        matches!(self, Channel::Xrotation | Channel::Yrotation | Channel::Zrotation)
    }

    pub fn is_position(self) -> bool {
        !self.is_rotation()
    }
}

impl std::fmt::Display for Channel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Largest rotation channel value accepted (degrees): exporters may unwrap a turning root over
/// many turns, but not over a hundred thousand degrees.
pub const MAX_ROTATION_DEG: f32 = 1.0e5;
/// Largest position channel value accepted (the file's units: 10⁷ is 10 km in millimetres).
pub const MAX_POSITION: f32 = 1.0e7;
/// Longest frame time accepted (seconds).
pub const MAX_FRAME_TIME_S: f32 = 10.0;

/// One `ROOT` or `JOINT` of the hierarchy.
#[derive(Clone, Debug)]
pub struct BvhJoint {
    pub name: String,
    /// Index into [`Bvh::joints`]; joints are in file (depth-first) order, root first, so a
    /// parent always comes before its children.
    pub parent: Option<usize>,
    /// `OFFSET`, in the file's units.
    pub offset: Vec3,
    /// In listed order.
    pub channels: Vec<Channel>,
    /// Index of this joint's first value within a frame row.
    pub channel_start: usize,
    /// In file order.
    pub children: Vec<usize>,
    /// The `End Site` offset, if the joint has one.
    pub end_site: Option<Vec3>,
}

/// A BVH file: hierarchy plus motion.
#[derive(Clone, Debug)]
pub struct Bvh {
    pub joints: Vec<BvhJoint>,
    /// Seconds per frame.
    pub frame_time: f32,
    pub num_channels: usize,
    /// `num_frames * num_channels` values, row-major (one row per frame), angles in degrees.
    pub frames: Vec<f32>,
}

impl Bvh {
    /// Reads a `.bvh` (or `.bvh.gz`) file.
    pub fn read(path: &Path) -> Result<Bvh> {
        Self::parse(&read_text(path)?, path)
    }

    /// Parses BVH text; `path` only names the source in errors.
    pub fn parse(text: &str, path: &Path) -> Result<Bvh> {
        let text = text.strip_prefix('\u{feff}').unwrap_or(text);
        let mut p = Parser { path, tokens: Tokens::new(text), joint_lines: Vec::new() };
        let (joints, num_channels) = p.hierarchy()?;
        // Each value's channel, for the range check of the frame rows.
        let mut columns = vec![(Channel::Xposition, ""); num_channels];
        for j in &joints {
            for (k, &c) in j.channels.iter().enumerate() {
                columns[j.channel_start + k] = (c, j.name.as_str());
            }
        }
        let (frame_time, frames) = p.motion(&columns)?;
        Ok(Bvh { joints, frame_time, num_channels, frames })
    }

    pub fn num_frames(&self) -> usize {
        self.frames.len().checked_div(self.num_channels).unwrap_or(0)
    }

    /// Frames per second, `1 / frame_time`.
    pub fn fps(&self) -> f32 {
        1.0 / self.frame_time
    }

    /// The first joint called `name`.
    pub fn joint_index(&self, name: &str) -> Option<usize> {
        self.joints.iter().position(|j| j.name == name)
    }

    /// The values of frame `f`. Panics if `f >= num_frames()`.
    pub fn frame(&self, f: usize) -> &[f32] {
        let n = self.num_channels;
        &self.frames[f * n..(f + 1) * n]
    }

    /// The root's X/Y/Zposition channels at frame `f` (0 for any that are absent).
    pub fn root_translation(&self, f: usize) -> Vec3 {
        if self.joints.is_empty() { Vec3::ZERO } else { self.local_translation(f, 0) }
    }

    /// A joint's X/Y/Zposition channels at frame `f` (0 for any that are absent). BVH adds them
    /// to the joint's offset; CMU files have them on the root only.
    pub fn local_translation(&self, f: usize, joint: usize) -> Vec3 {
        self.local_translation_f64(f, joint).as_vec3()
    }

    /// Local rotation of a joint at frame `f`: the product of its rotation channels in listed
    /// order, angles in degrees, e.g. channels "Zrotation Yrotation Xrotation" give
    /// R = Rz·Ry·Rx (column vectors, right-handed).
    pub fn local_rotation(&self, f: usize, joint: usize) -> Mat3 {
        self.local_rotation_f64(f, joint).as_mat3()
    }

    /// Global rotations G_j = G_parent · local_j for every joint.
    pub fn global_rotations(&self, f: usize) -> Vec<Mat3> {
        self.global_rotations_f64(f).iter().map(DMat3::as_mat3).collect()
    }

    /// BVH's own forward kinematics: joint positions in file units,
    /// x_root = offset_root + root_translation, x_j = x_parent + G_parent · offset_j
    /// (a non-root joint's own position channels, if any, are added to its offset).
    pub fn joint_positions(&self, f: usize) -> Vec<Vec3> {
        let globals = self.global_rotations_f64(f);
        let mut positions: Vec<DVec3> = Vec::with_capacity(self.joints.len());
        for (j, joint) in self.joints.iter().enumerate() {
            let local = joint.offset.as_dvec3() + self.local_translation_f64(f, j);
            let x = match joint.parent {
                Some(p) => positions[p] + globals[p] * local,
                None => local,
            };
            positions.push(x);
        }
        positions.iter().map(|x| x.as_vec3()).collect()
    }

    /// This joint's slice of frame `f`, paired with its channels.
    fn joint_values(&self, f: usize, joint: usize) -> impl Iterator<Item = (Channel, f64)> + '_ {
        let j = &self.joints[joint];
        let values = &self.frame(f)[j.channel_start..j.channel_start + j.channels.len()];
        j.channels.iter().copied().zip(values.iter().map(|&v| f64::from(v)))
    }

    fn local_translation_f64(&self, f: usize, joint: usize) -> DVec3 {
        let mut t = DVec3::ZERO;
        for (c, v) in self.joint_values(f, joint) {
            match c {
                Channel::Xposition => t.x = v,
                Channel::Yposition => t.y = v,
                Channel::Zposition => t.z = v,
                _ => {}
            }
        }
        t
    }

    fn local_rotation_f64(&self, f: usize, joint: usize) -> DMat3 {
        self.joint_values(f, joint).fold(DMat3::IDENTITY, |r, (c, degrees)| {
            let a = degrees.to_radians();
            match c {
                Channel::Xrotation => r * DMat3::from_rotation_x(a),
                Channel::Yrotation => r * DMat3::from_rotation_y(a),
                Channel::Zrotation => r * DMat3::from_rotation_z(a),
                _ => r,
            }
        })
    }

    fn global_rotations_f64(&self, f: usize) -> Vec<DMat3> {
        let mut globals: Vec<DMat3> = Vec::with_capacity(self.joints.len());
        for (j, joint) in self.joints.iter().enumerate() {
            let local = self.local_rotation_f64(f, j);
            globals.push(match joint.parent {
                Some(p) => globals[p] * local,
                None => local,
            });
        }
        globals
    }
}

/// Whitespace-separated tokens with their 1-based line numbers, plus access to the raw lines
/// that follow (the frame rows are read line by line).
struct Tokens<'a> {
    lines: std::iter::Enumerate<Lines<'a>>,
    words: SplitWhitespace<'a>,
    /// Line of the words being split; at end of file, the last line.
    line: usize,
    peeked: Option<(usize, &'a str)>,
}

impl<'a> Tokens<'a> {
    fn new(text: &'a str) -> Self {
        Tokens { lines: text.lines().enumerate(), words: "".split_whitespace(), line: 1, peeked: None }
    }

    fn next(&mut self) -> Option<(usize, &'a str)> {
        if let Some(t) = self.peeked.take() {
            return Some(t);
        }
        loop {
            if let Some(w) = self.words.next() {
                return Some((self.line, w));
            }
            let (i, l) = self.lines.next()?;
            self.line = i + 1;
            self.words = l.split_whitespace();
        }
    }

    fn peek(&mut self) -> Option<(usize, &'a str)> {
        if self.peeked.is_none() {
            self.peeked = self.next();
        }
        self.peeked
    }

    /// A token left on the current line, if any.
    fn rest_of_line(&mut self) -> Option<(usize, &'a str)> {
        self.peeked.take().or_else(|| self.words.next().map(|w| (self.line, w)))
    }
}

/// Words that may follow a `CHANNELS` list: seeing one early means the count was too high.
const KEYWORDS: [&str; 8] = ["ROOT", "JOINT", "End", "OFFSET", "CHANNELS", "MOTION", "{", "}"];

/// A joint whose `{` has been read but not its `}`.
struct Open {
    joint: usize,
    line: usize,
    has_offset: bool,
    has_channels: bool,
}

struct Parser<'a> {
    path: &'a Path,
    tokens: Tokens<'a>,
    /// Line of each joint's name, for duplicate-name errors.
    joint_lines: Vec<usize>,
}

impl<'a> Parser<'a> {
    fn err(&self, line: usize, msg: impl Into<String>) -> GeometryError {
        GeometryError::parse(self.path, line, msg)
    }

    /// The next token, or an end-of-file error saying what was expected.
    fn next(&mut self, what: &str) -> Result<(usize, &'a str)> {
        match self.tokens.next() {
            Some(t) => Ok(t),
            None => Err(self.err(self.tokens.line, format!("unexpected end of file: expected {what}"))),
        }
    }

    fn expect(&mut self, keyword: &str) -> Result<usize> {
        let (line, t) = self.next(&format!("'{keyword}'"))?;
        if t == keyword { Ok(line) } else { Err(self.err(line, format!("expected '{keyword}', found '{t}'"))) }
    }

    /// A finite number.
    fn number(&mut self, what: &str) -> Result<(usize, f32)> {
        let (line, t) = self.next(what)?;
        match t.parse::<f32>() {
            Ok(v) if v.is_finite() => Ok((line, v)),
            _ => Err(self.err(line, format!("{what}: '{t}' is not a finite number"))),
        }
    }

    fn count(&mut self, what: &str) -> Result<(usize, usize)> {
        let (line, t) = self.next(what)?;
        match t.parse::<usize>() {
            Ok(n) => Ok((line, n)),
            Err(_) => Err(self.err(line, format!("{what}: '{t}' is not a non-negative integer"))),
        }
    }

    fn offset(&mut self) -> Result<Vec3> {
        let (_, x) = self.number("OFFSET x")?;
        let (_, y) = self.number("OFFSET y")?;
        let (_, z) = self.number("OFFSET z")?;
        Ok(Vec3::new(x, y, z))
    }

    /// `HIERARCHY ROOT ... { ... }`: the joints and the total channel count.
    fn hierarchy(&mut self) -> Result<(Vec<BvhJoint>, usize)> {
        self.expect("HIERARCHY")?;
        let root_line = self.expect("ROOT")?;
        let mut joints = Vec::new();
        let mut open = Vec::new();
        let mut num_channels = 0;
        self.open_joint(&mut joints, &mut open, None, root_line, num_channels)?;

        while let Some(top) = open.last_mut() {
            let j = top.joint;
            let Some((line, tok)) = self.tokens.next() else {
                let msg = format!(
                    "unexpected end of file inside the hierarchy: joint '{}' opened at line {} is not closed",
                    joints[j].name, top.line
                );
                return Err(self.err(self.tokens.line, msg));
            };
            match tok {
                "OFFSET" => {
                    if top.has_offset {
                        return Err(self.err(line, format!("joint '{}' has a second OFFSET", joints[j].name)));
                    }
                    top.has_offset = true;
                    joints[j].offset = self.offset()?;
                }
                "CHANNELS" => {
                    if top.has_channels {
                        return Err(self.err(line, format!("joint '{}' has a second CHANNELS", joints[j].name)));
                    }
                    top.has_channels = true;
                    let channels = self.channels(line)?;
                    joints[j].channel_start = num_channels;
                    num_channels += channels.len();
                    joints[j].channels = channels;
                }
                "JOINT" => self.open_joint(&mut joints, &mut open, Some(j), line, num_channels)?,
                "End" => {
                    if joints[j].end_site.is_some() {
                        return Err(self.err(line, format!("joint '{}' has a second End Site", joints[j].name)));
                    }
                    self.expect("Site")?;
                    self.expect("{")?;
                    self.expect("OFFSET")?;
                    joints[j].end_site = Some(self.offset()?);
                    self.expect("}")?;
                }
                "}" => {
                    if !top.has_offset {
                        return Err(self.err(line, format!("joint '{}' has no OFFSET", joints[j].name)));
                    }
                    open.pop();
                }
                "{" => return Err(self.err(line, "unbalanced braces: unexpected '{'")),
                "MOTION" => {
                    let msg = format!(
                        "unbalanced braces: MOTION reached while joint '{}' opened at line {} is not closed",
                        joints[j].name, top.line
                    );
                    return Err(self.err(line, msg));
                }
                "ROOT" => {
                    return Err(self.err(line, "ROOT inside a joint (only one ROOT is supported)"));
                }
                other => {
                    return Err(self.err(line, format!("unexpected '{other}' in the hierarchy")));
                }
            }
        }
        Ok((joints, num_channels))
    }

    /// After `ROOT` or `JOINT`: the name and `{`; registers the joint and opens it.
    fn open_joint(
        &mut self,
        joints: &mut Vec<BvhJoint>,
        open: &mut Vec<Open>,
        parent: Option<usize>,
        line: usize,
        channel_start: usize,
    ) -> Result<()> {
        let (name_line, name) = self.next("a joint name")?;
        if KEYWORDS.contains(&name) {
            return Err(self.err(name_line, format!("expected a joint name, found '{name}'")));
        }
        if let Some(first) = joints.iter().position(|j: &BvhJoint| j.name == name) {
            let msg = format!("duplicate joint name '{name}' (first at line {})", self.joint_lines[first]);
            return Err(self.err(name_line, msg));
        }
        self.expect("{")?;
        let index = joints.len();
        if let Some(p) = parent {
            joints[p].children.push(index);
        }
        self.joint_lines.push(name_line);
        joints.push(BvhJoint {
            name: name.to_string(),
            parent,
            offset: Vec3::ZERO,
            channels: Vec::new(),
            channel_start,
            children: Vec::new(),
            end_site: None,
        });
        open.push(Open { joint: index, line, has_offset: false, has_channels: false });
        Ok(())
    }

    /// After `CHANNELS` (at `line`): the count and exactly that many channel names.
    fn channels(&mut self, line: usize) -> Result<Vec<Channel>> {
        let (_, n) = self.count("CHANNELS count")?;
        let mut channels: Vec<Channel> = Vec::new();
        while channels.len() < n {
            let (l, t) = self.next("a channel name")?;
            let Some(c) = Channel::from_name(t) else {
                if KEYWORDS.contains(&t) {
                    let msg = format!("CHANNELS declares {n} channels but lists {}", channels.len());
                    return Err(self.err(line, msg));
                }
                return Err(self.err(l, format!("unknown channel name '{t}'")));
            };
            if channels.contains(&c) {
                return Err(self.err(l, format!("channel {c} listed twice")));
            }
            channels.push(c);
        }
        // Channel names beyond the count: report how many were listed in all.
        let mut listed = n;
        while let Some((_, t)) = self.tokens.peek() {
            if Channel::from_name(t).is_none() {
                break;
            }
            self.tokens.next();
            listed += 1;
        }
        if listed != n {
            return Err(self.err(line, format!("CHANNELS declares {n} channels but lists {listed}")));
        }
        Ok(channels)
    }

    /// `MOTION Frames: n Frame Time: t` then the frame rows: the frame time and the values.
    /// `columns` is each value's (channel, joint name). Finite values no motion capture holds are
    /// refused too: a rotation beyond ±[`MAX_ROTATION_DEG`], a position beyond ±[`MAX_POSITION`],
    /// a frame time above [`MAX_FRAME_TIME_S`].
    fn motion(&mut self, columns: &[(Channel, &str)]) -> Result<(f32, Vec<f32>)> {
        let num_channels = columns.len();
        match self.tokens.next() {
            Some((_, "MOTION")) => {}
            Some((l, "}")) => return Err(self.err(l, "unbalanced braces: '}' with no joint open")),
            Some((l, "ROOT")) => return Err(self.err(l, "a second ROOT (only one is supported)")),
            Some((l, t)) => {
                return Err(self.err(l, format!("expected MOTION after the hierarchy, found '{t}'")));
            }
            None => {
                return Err(self.err(self.tokens.line, "missing MOTION section: the file ends after the hierarchy"));
            }
        }
        let frames_line = self.expect("Frames:")?;
        let (_, declared) = self.count("frame count")?;
        self.expect("Frame")?;
        self.expect("Time:")?;
        let (time_line, frame_time) = self.number("frame time")?;
        if frame_time <= 0.0 {
            return Err(self.err(time_line, format!("frame time must be positive, got {frame_time}")));
        }
        if frame_time > MAX_FRAME_TIME_S {
            return Err(self.err(time_line, format!("frame time {frame_time} s is above {MAX_FRAME_TIME_S} s")));
        }
        if let Some((l, t)) = self.tokens.rest_of_line() {
            return Err(self.err(l, format!("unexpected '{t}' after the frame time")));
        }

        // One row per non-blank line; the capacity guess is capped against absurd headers.
        let mut frames = Vec::with_capacity(declared.min(1 << 16).saturating_mul(num_channels));
        let mut found = 0;
        let mut row = Vec::with_capacity(num_channels);
        for (i, text) in self.tokens.lines.by_ref() {
            let line = i + 1;
            row.clear();
            row.extend(text.split_whitespace());
            if row.is_empty() {
                continue;
            }
            if found == declared {
                let msg = format!("more frame lines than the {declared} declared by 'Frames:' at line {frames_line}");
                return Err(GeometryError::parse(self.path, line, msg));
            }
            if row.len() != num_channels {
                let msg = format!("frame {}: expected {num_channels} values, got {}", found + 1, row.len());
                return Err(GeometryError::parse(self.path, line, msg));
            }
            for (k, word) in row.iter().enumerate() {
                match word.parse::<f32>() {
                    Ok(v) if v.is_finite() => {
                        let (channel, joint) = columns[k];
                        let (limit, unit) =
                            if channel.is_rotation() { (MAX_ROTATION_DEG, "°") } else { (MAX_POSITION, " units") };
                        if v.abs() > limit {
                            let msg = format!(
                                "frame {}: joint '{joint}' {channel} = {v}{unit} is beyond ±{limit}{unit}",
                                found + 1
                            );
                            return Err(GeometryError::parse(self.path, line, msg));
                        }
                        frames.push(v)
                    }
                    _ => {
                        let msg = format!("frame {}: value {} '{word}' is not a finite number", found + 1, k + 1);
                        return Err(GeometryError::parse(self.path, line, msg));
                    }
                }
            }
            found += 1;
        }
        if found < declared {
            let msg = format!("'Frames:' declares {declared} frames but only {found} frame lines were found");
            return Err(self.err(frames_line, msg));
        }
        Ok((frame_time, frames))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tokens_carry_line_numbers_and_peek() {
        let mut t = Tokens::new("a b\n\n  c\r\nd");
        assert_eq!(t.next(), Some((1, "a")));
        assert_eq!(t.peek(), Some((1, "b")));
        assert_eq!(t.next(), Some((1, "b")));
        assert_eq!(t.next(), Some((3, "c")));
        assert_eq!(t.rest_of_line(), None);
        assert_eq!(t.next(), Some((4, "d")));
        assert_eq!(t.next(), None);
        assert_eq!(t.line, 4);
    }

    #[test]
    fn channel_names_round_trip() {
        for c in [
            Channel::Xposition,
            Channel::Yposition,
            Channel::Zposition,
            Channel::Xrotation,
            Channel::Yrotation,
            Channel::Zrotation,
        ] {
            assert_eq!(Channel::from_name(c.name()), Some(c));
            assert_eq!(c.is_rotation(), !c.is_position());
        }
        assert_eq!(Channel::from_name("xrotation"), None);
    }

    #[test]
    fn leading_dot_frame_time_and_bom() {
        let text = "\u{feff}HIERARCHY\nROOT R\n{\nOFFSET 0 0 0\nCHANNELS 1 Xposition\n}\nMOTION\nFrames: 1\nFrame Time: .0083333\n5\n";
        let b = Bvh::parse(text, Path::new("t.bvh")).expect("parses");
        assert!((b.fps() - 120.0).abs() < 0.01);
        assert_eq!(b.root_translation(0), Vec3::new(5.0, 0.0, 0.0));
    }
}
