//! A contact sheet of `twolayer render` outputs: one row per view (frame, camera), one column per
//! panel cut from the render folders' strips (`<frame>_<camera>[_baseline].png`: captured |
//! rendered | error), so renders of several runs or drivers of the same views sit side by side.

use crate::run::error::TrainError;
use data::image::Image8;
use std::path::{Path, PathBuf};

/// One column: which render folder, which strip of it, which panel of the strip.
#[derive(Clone, Debug)]
pub struct Column {
    /// The render folder (a `twolayer render` output) the strip is read from.
    pub dir: PathBuf,
    /// `false`: the avatar's strip; `true`: the baseline's (`_baseline`).
    pub baseline: bool,
    /// 0 captured, 1 rendered, 2 error.
    pub panel: usize,
}

impl Column {
    /// The column of `panel` in `dir`'s strips (the baseline's with `baseline`).
    pub fn new(dir: &Path, baseline: bool, panel: usize) -> Column {
        Column { dir: dir.to_path_buf(), baseline, panel }
    }
}

/// The sheet of `views` (dataset frame, camera name) × `columns`, every panel at the strips'
/// height; a missing strip or one of another size is an error naming the file.
pub fn contact_sheet(views: &[(usize, String)], columns: &[Column]) -> Result<Image8, TrainError> {
    let mut panels = Vec::with_capacity(views.len() * columns.len());
    for (f, cam) in views {
        for c in columns {
            let path = c.dir.join(format!("{f:06}_{cam}{}.png", if c.baseline { "_baseline" } else { "" }));
            let strip = Image8::read(&path)?.into_rgb();
            if strip.width % 3 != 0 || c.panel > 2 {
                return Err(TrainError::invalid(
                    &path,
                    format!("{} px wide: not a strip of three panels", strip.width),
                ));
            }
            panels.push((path, strip));
        }
    }
    let (w, h) = panels.first().map_or((0, 0), |(_, s)| (s.width / 3, s.height));
    if let Some((path, s)) = panels.iter().find(|(_, s)| (s.width / 3, s.height) != (w, h)) {
        return Err(TrainError::invalid(path, format!("{}×{} strip beside {}×{} panels", s.width, s.height, w, h)));
    }
    let cols = columns.len();
    let mut sheet = Image8::new(cols * w, views.len() * h, 3);
    for (k, (_, strip)) in panels.iter().enumerate() {
        let (row, col, panel) = (k / cols, k % cols, columns[k % cols].panel);
        for y in 0..h {
            let src = &strip.data[3 * (y * strip.width + panel * w)..][..3 * w];
            let o = 3 * ((row * h + y) * cols * w + col * w);
            sheet.data[o..o + 3 * w].copy_from_slice(src);
        }
    }
    Ok(sheet)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 3-panel strip whose panel `p` is filled with `base + p`.
    fn strip(path: &Path, w: usize, h: usize, base: u8) {
        let mut s = Image8::new(3 * w, h, 3);
        for y in 0..h {
            for x in 0..3 * w {
                let v = base + (x / w) as u8;
                s.data[3 * (y * 3 * w + x)..][..3].copy_from_slice(&[v, v, v]);
            }
        }
        s.write(path).unwrap();
    }

    #[test]
    fn panels_land_in_their_row_and_column() {
        let dir = tempfile::tempdir().unwrap();
        let (a, b) = (dir.path().join("a"), dir.path().join("b"));
        std::fs::create_dir_all(&a).unwrap();
        std::fs::create_dir_all(&b).unwrap();
        strip(&a.join("000007_cam01.png"), 4, 2, 10);
        strip(&a.join("000007_cam01_baseline.png"), 4, 2, 20);
        strip(&b.join("000007_cam01.png"), 4, 2, 30);
        strip(&a.join("000009_cam02.png"), 4, 2, 40);
        strip(&a.join("000009_cam02_baseline.png"), 4, 2, 50);
        strip(&b.join("000009_cam02.png"), 4, 2, 60);
        let cols =
            [Column::new(&a, false, 0), Column::new(&b, false, 1), Column::new(&a, true, 1), Column::new(&a, false, 2)];
        let views = [(7, "cam01".to_string()), (9, "cam02".to_string())];
        let sheet = contact_sheet(&views, &cols).unwrap();
        assert_eq!((sheet.width, sheet.height), (16, 4));
        let at = |x: usize, y: usize| sheet.data[3 * (y * 16 + x)];
        // Row 0: captured of a (10), b's render (31), a's baseline render (21), a's error (12).
        assert_eq!([at(0, 0), at(5, 1), at(9, 0), at(15, 1)], [10, 31, 21, 12]);
        assert_eq!([at(0, 2), at(5, 3), at(9, 2), at(15, 3)], [40, 61, 51, 42]);
        // A missing strip names its file.
        let e = contact_sheet(&[(8, "cam01".into())], &cols).unwrap_err().to_string();
        assert!(e.contains("000008_cam01.png"), "{e}");
    }
}
