//! `QGC WPL 110` mission text files (`.waypoints`): reader and writer.
//!
//! A header line `QGC WPL 110`, then one tab-separated row per item:
//! `seq current frame command p1 p2 p3 p4 x y z autocontinue`, with x/y in
//! degrees for global frames (metres for the local frame) and z in metres.
//! Row 0 is home (QGC's `_loadTextMissionFile`, MAVProxy, ArduPilot): it
//! becomes [`MissionFile::home`] (its altitude read as AMSL) and the items
//! are renumbered from 0, as PX4 numbers them. DO_JUMP's p1 in the file is a
//! row number (home = 0, ArduPilot's numbering), so it is shifted by one on
//! the way in and out. The `current` column is not kept: missions start at
//! item 0 (the reader sets `current` on item 0 only). NaN is written `NaN`;
//! `nan`/`NaN` are read.

use std::fmt::Write as _;

use super::{cmd, FileError, MissionFile, MissionItem};
use crate::math::geo::Geodetic;

/// The header line.
pub const HEADER: &str = "QGC WPL 110";

const COLUMNS: [&str; 12] = [
    "seq",
    "current",
    "frame",
    "command",
    "param1",
    "param2",
    "param3",
    "param4",
    "x/latitude",
    "y/longitude",
    "z/altitude",
    "autocontinue",
];

/// Parses WPL text; `file` names the file in errors.
pub fn parse(text: &str, file: &str) -> Result<MissionFile, FileError> {
    let ferr = |line: usize, row: Option<usize>, col: &str, msg: String| FileError::Field {
        file: file.to_string(),
        location: format!("line {line}"),
        item: row,
        field: col.to_string(),
        msg,
    };
    let mut lines = text
        .lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.trim_end_matches('\r')));
    let (_, head) = lines
        .by_ref()
        .find(|(_, l)| !l.trim().is_empty())
        .ok_or_else(|| {
            ferr(
                1,
                None,
                "header",
                format!("empty file (expected '{HEADER}')"),
            )
        })?;
    if head.trim() != HEADER {
        return Err(ferr(
            1,
            None,
            "header",
            format!("expected '{HEADER}', found '{}'", head.trim()),
        ));
    }
    let mut rows: Vec<(usize, [f64; 12])> = Vec::new();
    for (ln, line) in lines {
        if line.trim().is_empty() {
            continue;
        }
        // QGC writes tabs; hand-edited files often have spaces.
        let cells: Vec<&str> = line.split(['\t', ' ']).filter(|c| !c.is_empty()).collect();
        let row = rows.len();
        if cells.len() != 12 {
            return Err(ferr(
                ln,
                Some(row),
                "(row)",
                format!(
                    "expected 12 tab-separated columns ({}), found {}",
                    COLUMNS.join(" "),
                    cells.len()
                ),
            ));
        }
        let mut v = [0.0; 12];
        for (k, c) in cells.iter().enumerate() {
            v[k] = c.parse::<f64>().map_err(|_| {
                ferr(
                    ln,
                    Some(row),
                    COLUMNS[k],
                    format!("expected a number, found '{c}'"),
                )
            })?;
            let integer = matches!(k, 0..=3 | 11);
            if integer && (v[k].fract() != 0.0 || v[k] < 0.0 || !v[k].is_finite()) {
                return Err(ferr(
                    ln,
                    Some(row),
                    COLUMNS[k],
                    format!("expected a non-negative integer, found '{c}'"),
                ));
            }
        }
        if v[0] as usize != row {
            return Err(ferr(
                ln,
                Some(row),
                "seq",
                format!(
                    "expected {row} (rows are numbered from 0, home first), found {}",
                    v[0]
                ),
            ));
        }
        if v[2] > u8::MAX as f64 {
            return Err(ferr(
                ln,
                Some(row),
                "frame",
                format!("out of range: {}", v[2]),
            ));
        }
        if v[3] > u16::MAX as f64 {
            return Err(ferr(
                ln,
                Some(row),
                "command",
                format!("out of range: {}", v[3]),
            ));
        }
        rows.push((ln, v));
    }
    let Some((hl, h)) = rows.first() else {
        return Err(ferr(2, None, "home", "missing row 0 (home)".into()));
    };
    let home = Geodetic::new(h[8], h[9], h[10]);
    if !home.is_valid() {
        return Err(ferr(
            *hl,
            Some(0),
            "x/latitude",
            format!("home position out of range: {}, {}, {}", h[8], h[9], h[10]),
        ));
    }
    let n = rows.len() - 1;
    let mut items = Vec::with_capacity(n);
    for (ln, v) in rows.iter().skip(1) {
        let seq = (v[0] as usize - 1) as u16;
        let frame = v[2] as u8;
        let command = v[3] as u16;
        let mut it = MissionItem::new(seq, frame, command);
        it.current = (seq == 0) as u8;
        it.param1 = v[4] as f32;
        it.param2 = v[5] as f32;
        it.param3 = v[6] as f32;
        it.param4 = v[7] as f32;
        it.x = MissionItem::encode_coord(frame, v[8]);
        it.y = MissionItem::encode_coord(frame, v[9]);
        it.z = v[10] as f32;
        it.autocontinue = (v[11] != 0.0) as u8;
        if command == cmd::DO_JUMP {
            if !(v[4] >= 1.0 && v[4].fract() == 0.0 && (v[4] as usize) <= n) {
                return Err(ferr(
                    *ln,
                    Some(seq as usize + 1),
                    "param1",
                    format!("DO_JUMP target row {} is not an item row (1..={n})", v[4]),
                ));
            }
            it.param1 = (v[4] - 1.0) as f32;
        }
        items.push(it);
    }
    Ok(MissionFile::new(home, items))
}

/// The WPL text of a mission (home as row 0).
pub fn to_string(m: &MissionFile) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "{HEADER}");
    let h = &m.home;
    let _ = writeln!(
        s,
        "0\t0\t0\t16\t0\t0\t0\t0\t{}\t{}\t{}\t1",
        h.lat_deg, h.lon_deg, h.alt_m
    );
    for it in &m.items {
        let p1 = if it.command == cmd::DO_JUMP {
            it.param1 + 1.0
        } else {
            it.param1
        };
        let _ = writeln!(
            s,
            "{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}",
            it.seq as u32 + 1,
            it.current,
            it.frame,
            it.command,
            p1,
            it.param2,
            it.param3,
            it.param4,
            it.x_f64(),
            it.y_f64(),
            it.z,
            it.autocontinue
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = "QGC WPL 110\n\
0\t1\t0\t16\t0\t0\t0\t0\t46.5191\t6.5668\t400\t1\n\
1\t0\t3\t22\t0\t0\t0\tnan\t46.5191\t6.5668\t5\t1\n\
2\t0\t3\t16\t2\t0\t0\t45\t46.51911\t6.5668\t5\t1\n\
3\t0\t2\t177\t2\t1\t0\t0\t0\t0\t0\t1\n\
4\t0\t2\t20\t0\t0\t0\t0\t0\t0\t0\t1\n";

    #[test]
    fn home_is_row_zero_and_items_renumber_from_zero() {
        let m = parse(GOOD, "good.waypoints").unwrap();
        assert_eq!(m.home, Geodetic::new(46.5191, 6.5668, 400.0));
        assert_eq!(m.items.len(), 4);
        assert_eq!(m.items[0].seq, 0);
        assert_eq!(m.items[0].command, 22);
        assert!(m.items[0].param4.is_nan());
        assert_eq!(m.items[1].x, 465_191_100);
        // Row 2 → seq 1.
        assert_eq!(m.items[2].param1, 1.0);
        assert!(m.validate("good.waypoints").is_ok());
    }

    #[test]
    fn round_trip_is_exact() {
        let m = parse(GOOD, "good.waypoints").unwrap();
        let text = to_string(&m);
        assert!(text.starts_with("QGC WPL 110\n0\t"));
        let back = parse(&text, "w.waypoints").unwrap();
        assert_eq!(format!("{m:?}"), format!("{back:?}"));
    }

    #[test]
    fn bad_files_name_the_file_line_and_field() {
        let e = parse(&GOOD.replace("QGC WPL 110", "QGC WPL 100"), "bad.waypoints").unwrap_err();
        assert!(
            e.to_string()
                .starts_with("bad.waypoints: line 1: field 'header'"),
            "{e}"
        );

        let e = parse(&GOOD.replace("2\t0\t3\t16", "2\t0\tx\t16"), "bad.waypoints").unwrap_err();
        assert!(
            e.to_string()
                .contains("line 4: field 'frame': expected a number, found 'x'"),
            "{e}"
        );
        assert!(matches!(e, FileError::Field { item: Some(2), .. }));

        let e = parse(&GOOD.replace("\t5\t1\n2", "\t5\n2"), "bad.waypoints").unwrap_err();
        assert!(
            e.to_string().contains("line 3: field '(row)': expected 12"),
            "{e}"
        );

        let e = parse(
            &GOOD.replace("3\t0\t2\t177", "5\t0\t2\t177"),
            "bad.waypoints",
        )
        .unwrap_err();
        assert!(e.to_string().contains("field 'seq'"), "{e}");

        let e = parse(&GOOD.replace("177\t2\t1", "177\t0\t1"), "bad.waypoints").unwrap_err();
        assert!(
            e.to_string()
                .contains("field 'param1': DO_JUMP target row 0"),
            "{e}"
        );

        let e = parse("QGC WPL 110\n", "bad.waypoints").unwrap_err();
        assert!(e.to_string().contains("field 'home'"), "{e}");
    }
}
