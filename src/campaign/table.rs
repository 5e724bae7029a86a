//! Rows of `flights.csv`: one per flight, `controller`, `seed`, the varied
//! parameters, then every field of the flight's [`FlightReport`] in the
//! order `fly --json` writes them. The report is taken apart generically
//! (serialised, then read back field by field), so a field added to the
//! report becomes a column without a change here.
//!
//! Numbers are kept as the text `fly --json` prints (the shortest text that
//! reads back to the same `f64`), so the CSV round-trips exactly and every
//! statistic is computed from exactly what the file says. Units are the
//! report's (SI: s, m, rad, rad/s; `tilt_max_deg` in degrees).

use serde::de::{IgnoredAny, MapAccess, Visitor};
use serde::{Deserialize, Serialize};

use crate::fly::FlightReport;

/// One cell, typed as the JSON value it came from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Cell {
    Null,
    Bool(bool),
    /// A number, as its exact shortest text.
    Num(String),
    Text(String),
}

impl Cell {
    fn of_json(v: &serde_json::Value) -> Self {
        match v {
            serde_json::Value::Null => Cell::Null,
            serde_json::Value::Bool(b) => Cell::Bool(*b),
            serde_json::Value::Number(n) => Cell::Num(n.to_string()),
            serde_json::Value::String(s) => Cell::Text(s.clone()),
            // The report holds no nested values; keep one anyway, as JSON.
            other => Cell::Text(other.to_string()),
        }
    }

    /// The number in the cell, if it holds one.
    pub fn num(&self) -> Option<f64> {
        match self {
            Cell::Num(s) => s.parse().ok(),
            _ => None,
        }
    }

    fn text(&self) -> std::borrow::Cow<'_, str> {
        match self {
            Cell::Null => "".into(),
            Cell::Bool(b) => if *b { "true" } else { "false" }.into(),
            Cell::Num(s) | Cell::Text(s) => s.as_str().into(),
        }
    }
}

/// A flight's row: named cells in column order.
pub type Row = Vec<(String, Cell)>;

/// Field names of a serialised value in the order they were written.
struct KeysInOrder(Vec<String>);

impl<'de> Deserialize<'de> for KeysInOrder {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = KeysInOrder;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a JSON object")
            }
            fn visit_map<A: MapAccess<'de>>(self, mut m: A) -> Result<KeysInOrder, A::Error> {
                let mut keys = Vec::new();
                while let Some(k) = m.next_key::<String>()? {
                    m.next_value::<IgnoredAny>()?;
                    keys.push(k);
                }
                Ok(KeysInOrder(keys))
            }
        }
        d.deserialize_map(V)
    }
}

/// The report's fields in `fly --json` order. The values come from
/// `to_value` (no text round trip, so no parsing error); only the order is
/// read from the text.
pub fn report_fields(r: &FlightReport) -> Row {
    let text = serde_json::to_string(r).expect("a report serialises");
    let keys: KeysInOrder = serde_json::from_str(&text).expect("a report is an object");
    let value = serde_json::to_value(r).expect("a report serialises");
    keys.0
        .into_iter()
        .map(|k| {
            let c = value.get(&k).map_or(Cell::Null, Cell::of_json);
            (k, c)
        })
        .collect()
}

/// The row of one flight: `controller`, `seed`, the varied values, then the
/// report's fields (its `controller` is the leading column already).
pub fn flight_row(controller: &str, seed: u64, values: &[(String, f64)], report: Row) -> Row {
    let mut row: Row = vec![
        ("controller".into(), Cell::Text(controller.into())),
        ("seed".into(), Cell::Num(seed.to_string())),
    ];
    for (n, v) in values {
        let num = serde_json::Number::from_f64(*v).map_or(Cell::Null, |n| Cell::Num(n.to_string()));
        row.push((n.clone(), num));
    }
    for (k, c) in report {
        if !row.iter().any(|(n, _)| *n == k) {
            row.push((k, c));
        }
    }
    row
}

/// The columns of `rows`: every name in the order rows give them; a name
/// missing from earlier rows goes right after its predecessor in the row
/// that has it, so optional report fields stay where the report puts them.
pub fn columns(rows: &[Row]) -> Vec<String> {
    let mut cols: Vec<String> = Vec::new();
    for row in rows {
        let mut at = 0;
        for (k, _) in row {
            match cols.iter().position(|c| c == k) {
                Some(i) => at = i + 1,
                None => {
                    cols.insert(at, k.clone());
                    at += 1;
                }
            }
        }
    }
    cols
}

/// RFC 4180 quoting where a field needs it.
fn quote(s: &str) -> std::borrow::Cow<'_, str> {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\"")).into()
    } else {
        s.into()
    }
}

/// `flights.csv`: the header row, then one row per flight (empty = null).
pub fn to_csv(rows: &[Row]) -> String {
    let cols = columns(rows);
    let mut out = cols.iter().map(|c| quote(c)).collect::<Vec<_>>().join(",");
    out.push('\n');
    for row in rows {
        let line: Vec<_> = cols
            .iter()
            .map(|c| {
                row.iter()
                    .find(|(k, _)| k == c)
                    .map_or(String::new(), |(_, v)| quote(&v.text()).into_owned())
            })
            .collect();
        out += &line.join(",");
        out.push('\n');
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn optional_columns_keep_their_place() {
        let r = |ks: &[&str]| -> Row { ks.iter().map(|k| (k.to_string(), Cell::Null)).collect() };
        assert_eq!(
            columns(&[r(&["a", "b", "d"]), r(&["a", "b", "c", "d"])]),
            ["a", "b", "c", "d"]
        );
        assert_eq!(
            columns(&[r(&["a", "d"]), r(&["a", "b", "c", "d"])]),
            ["a", "b", "c", "d"]
        );
    }

    #[test]
    fn quotes_only_what_needs_it() {
        let rows = vec![vec![
            ("x".to_string(), Cell::Text("a, \"b\"".into())),
            ("y".to_string(), Cell::Num("1e-7".into())),
            ("z".to_string(), Cell::Bool(false)),
            ("w".to_string(), Cell::Null),
        ]];
        assert_eq!(to_csv(&rows), "x,y,z,w\n\"a, \"\"b\"\"\",1e-7,false,\n");
    }

    #[test]
    fn numbers_read_back_exactly() {
        for x in [0.1, 1.0 / 3.0, 1e-300, 123456.789e10, f64::MIN_POSITIVE] {
            let c = Cell::of_json(&serde_json::json!(x));
            assert_eq!(c.num(), Some(x));
        }
    }
}
