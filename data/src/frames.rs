//! Frame selections written `A..B[:STEP]` (half-open; `A..` runs to the end).

use std::str::FromStr;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FrameRange {
    pub start: usize,
    pub end: Option<usize>,
    pub step: usize,
}

impl FromStr for FrameRange {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let bad = || format!("frames must look like A..B or A..B:STEP, got '{s}'");
        let (range, step) = match s.split_once(':') {
            Some((r, st)) => (r, st.parse::<usize>().map_err(|_| bad())?),
            None => (s, 1),
        };
        let (a, b) = range.split_once("..").ok_or_else(bad)?;
        let start = if a.is_empty() { 0 } else { a.parse().map_err(|_| bad())? };
        let end = if b.is_empty() { None } else { Some(b.parse().map_err(|_| bad())?) };
        if step == 0 || end.is_some_and(|e| e <= start) {
            return Err(bad());
        }
        Ok(FrameRange { start, end, step })
    }
}

impl std::fmt::Display for FrameRange {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.end {
            Some(e) => write!(f, "{}..{e}:{}", self.start, self.step),
            None => write!(f, "{}..:{}", self.start, self.step),
        }
    }
}

impl FrameRange {
    /// The selected frames of a clip of `n` frames, or a message if the range runs past it.
    pub fn frames(&self, n: usize) -> Result<Vec<usize>, String> {
        let end = self.end.unwrap_or(n);
        if end > n || self.start >= n {
            return Err(format!("frames {}..{end} run past the clip's {n} frames", self.start));
        }
        Ok((self.start..end).step_by(self.step).collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_parse_and_select() {
        let r: FrameRange = "10..20:5".parse().unwrap();
        assert_eq!(r.frames(100).unwrap(), vec![10, 15]);
        assert_eq!("5..".parse::<FrameRange>().unwrap().frames(8).unwrap(), vec![5, 6, 7]);
        assert!("5..3".parse::<FrameRange>().is_err());
        assert!("1..4:0".parse::<FrameRange>().is_err());
        assert!("0..10".parse::<FrameRange>().unwrap().frames(5).unwrap_err().contains("5 frames"));
    }
}
