//! CSV recordings: a header row, then one row per tick and side, for PlotJuggler or pandas.
//!
//! Columns, in order (all SI, in the side's device frame):
//!
//! - `side`: `master` or `slave`
//! - `tick`: tick number since the loop started (count)
//! - `t`: time of the tick since the loop started (s)
//! - `x`: device position, x (m)
//! - `y`: device position, y (m)
//! - `z`: device position, z (m)
//! - `vx`: device velocity, x (m/s)
//! - `vy`: device velocity, y (m/s)
//! - `vz`: device velocity, z (m/s)
//! - `fdx`: force the pipeline asked for (`force_desired`), x (N)
//! - `fdy`: force the pipeline asked for, y (N)
//! - `fdz`: force the pipeline asked for, z (N)
//! - `fax`: force sent to the device after the safety layer (`force_applied`), x (N)
//! - `fay`: force sent after the safety layer, y (N)
//! - `faz`: force sent after the safety layer, z (N)
//! - `fmx`: force measured or reported by the device (`force_measured`), x (N)
//! - `fmy`: force measured or reported by the device, y (N)
//! - `fmz`: force measured or reported by the device, z (N)
//! - `ftx`: fingertip force sent to the cutaneous device (`fingertip_force`), x (N)
//! - `fty`: fingertip force, y (N)
//! - `ftz`: fingertip force, z (N)
//! - `spx`: position set-point or latest remote position (`setpoint`), x (m)
//! - `spy`: set-point, y (m)
//! - `spz`: set-point, z (m)
//! - `aux0`: pipeline-defined value 0 (unit set by the pipeline)
//! - `aux1`: pipeline-defined value 1 (unit set by the pipeline)
//! - `aux2`: pipeline-defined value 2 (unit set by the pipeline)
//! - `aux3`: pipeline-defined value 3 (unit set by the pipeline)
//! - `safety`: safety-layer event bits of the tick (`servo::safety::Events`, decimal integer)
//! - `period_error`: lateness of the tick's start against its deadline (s)
//! - `compute_time`: time the tick's work took (s)
//!
//! Numbers are written in Rust's shortest round-trip form (`1e-7`, `-0.0`, `0.25`), so they read
//! back bit for bit; non-finite values are `NaN`, `inf` and `-inf`. Every row ends with a newline.
//!
//! [`read_csv`] takes only complete rows: a final line without its newline (the process died
//! mid-write) is ignored, and everything before it is returned. Anything else that does not parse
//! is an error naming the line and column.

use std::fs::File;
use std::io::{BufRead, BufReader, BufWriter, Write};
use std::path::Path;

use super::{RecordSink, Side, TickRecord, side_from_name};
use crate::error::{Error, Result};
use crate::units::Vec3;

/// The column names, in file order.
pub const COLUMNS: [&str; 31] = [
    "side",
    "tick",
    "t",
    "x",
    "y",
    "z",
    "vx",
    "vy",
    "vz",
    "fdx",
    "fdy",
    "fdz",
    "fax",
    "fay",
    "faz",
    "fmx",
    "fmy",
    "fmz",
    "ftx",
    "fty",
    "ftz",
    "spx",
    "spy",
    "spz",
    "aux0",
    "aux1",
    "aux2",
    "aux3",
    "safety",
    "period_error",
    "compute_time",
];

/// A [`RecordSink`] that writes a CSV file (see the [module docs](self) for the columns).
#[derive(Debug)]
pub struct CsvSink {
    out: BufWriter<File>,
}

impl CsvSink {
    /// Creates (or truncates) `path` and writes the header row, flushed at once so that even an
    /// empty recording reads back.
    pub fn create(path: impl AsRef<Path>) -> Result<CsvSink> {
        let mut out = BufWriter::new(File::create(path)?);
        writeln!(out, "{}", COLUMNS.join(","))?;
        out.flush()?;
        Ok(CsvSink { out })
    }
}

impl RecordSink for CsvSink {
    fn write(&mut self, r: &TickRecord) -> Result<()> {
        write_row(&mut self.out, r)?;
        Ok(())
    }

    /// Hands the buffered rows to the operating system: they survive a crash of the process
    /// (not a power loss; [`RecordSink::finish`] also syncs to disk).
    fn flush(&mut self) -> Result<()> {
        self.out.flush()?;
        Ok(())
    }

    fn finish(self: Box<Self>) -> Result<()> {
        let file = self.out.into_inner().map_err(|e| e.into_error())?;
        file.sync_all()?;
        Ok(())
    }
}

/// Writes one row; `{:?}` is Rust's shortest round-trip form, with an exponent for very large or
/// small magnitudes (unlike `{}`, which writes 1e-300 in full).
fn write_row(w: &mut impl Write, r: &TickRecord) -> std::io::Result<()> {
    write!(w, "{},{},{:?}", r.side.name(), r.tick, r.t)?;
    for v in [
        r.position,
        r.velocity,
        r.force_desired,
        r.force_applied,
        r.force_measured,
        r.fingertip_force,
        r.setpoint,
    ] {
        write!(w, ",{:?},{:?},{:?}", v.x, v.y, v.z)?;
    }
    for a in r.aux {
        write!(w, ",{a:?}")?;
    }
    writeln!(w, ",{},{:?},{:?}", r.safety, r.period_error, r.compute_time)
}

/// Reads a CSV recording back, in file order.
///
/// The header must be exactly [`COLUMNS`]. A final line without a newline is a row cut short by a
/// crash: it is ignored. Fails with [`Error::InvalidArgument`] naming the line (1 is the header)
/// and column of anything malformed, or [`Error::Io`].
pub fn read_csv(path: impl AsRef<Path>) -> Result<Vec<TickRecord>> {
    let path = path.as_ref();
    let mut input = BufReader::new(File::open(path)?);
    let mut line = Vec::new();
    let mut records = Vec::new();
    let mut number = 0;
    let mut header_seen = false;
    loop {
        line.clear();
        if input.read_until(b'\n', &mut line)? == 0 {
            break;
        }
        number += 1;
        let Some(text) = line.strip_suffix(b"\n") else {
            // Cut short by a crash: not a row.
            break;
        };
        let text = text.strip_suffix(b"\r").unwrap_or(text);
        let text = std::str::from_utf8(text)
            .map_err(|_| Error::invalid(format!("{}: line {number}: not UTF-8", path.display())))?;
        let row = Row {
            path,
            line: number,
            fields: text.split(',').collect(),
        };
        if number == 1 {
            row.check_header()?;
            header_seen = true;
        } else {
            records.push(row.record()?);
        }
    }
    if !header_seen {
        return Err(Error::invalid(format!(
            "{}: no header row: not a haptix CSV recording",
            path.display()
        )));
    }
    Ok(records)
}

/// One line being parsed, with what an error message needs.
struct Row<'a> {
    path: &'a Path,
    line: usize,
    fields: Vec<&'a str>,
}

impl Row<'_> {
    fn error(&self, message: impl std::fmt::Display) -> Error {
        Error::invalid(format!(
            "{}: line {}: {message}",
            self.path.display(),
            self.line
        ))
    }

    fn check_header(&self) -> Result<()> {
        if self.fields != COLUMNS {
            return Err(self.error(format_args!(
                "header is not that of a haptix CSV recording: expected {:?}, found {:?}",
                COLUMNS.join(","),
                self.fields.join(",")
            )));
        }
        Ok(())
    }

    fn record(&self) -> Result<TickRecord> {
        if self.fields.len() != COLUMNS.len() {
            return Err(self.error(format_args!(
                "expected {} columns, found {}",
                COLUMNS.len(),
                self.fields.len()
            )));
        }
        let mut next = Cursor { row: self, col: 0 };
        let side = next.side()?;
        let tick = next.parse::<u64>("an unsigned integer")?;
        Ok(TickRecord {
            side,
            tick,
            t: next.f64()?,
            position: next.vec3()?,
            velocity: next.vec3()?,
            force_desired: next.vec3()?,
            force_applied: next.vec3()?,
            force_measured: next.vec3()?,
            fingertip_force: next.vec3()?,
            setpoint: next.vec3()?,
            aux: [next.f64()?, next.f64()?, next.f64()?, next.f64()?],
            safety: next.parse::<u32>("an unsigned 32-bit integer")?,
            period_error: next.f64()?,
            compute_time: next.f64()?,
        })
    }
}

/// Walks the fields of a row left to right, in [`COLUMNS`] order.
struct Cursor<'r, 'a> {
    row: &'r Row<'a>,
    col: usize,
}

impl Cursor<'_, '_> {
    fn parse<T: std::str::FromStr>(&mut self, what: &str) -> Result<T> {
        let col = self.col;
        self.col += 1;
        let field = self.row.fields[col];
        field.parse().map_err(|_| {
            self.row.error(format_args!(
                "column {} ({}): expected {what}, found {field:?}",
                col + 1,
                COLUMNS[col]
            ))
        })
    }

    fn f64(&mut self) -> Result<f64> {
        self.parse("a number")
    }

    fn vec3(&mut self) -> Result<Vec3> {
        Ok(Vec3::new(self.f64()?, self.f64()?, self.f64()?))
    }

    fn side(&mut self) -> Result<Side> {
        let field = self.row.fields[self.col];
        self.col += 1;
        side_from_name(field).ok_or_else(|| {
            self.row.error(format_args!(
                "column 1 (side): expected \"master\" or \"slave\", found {field:?}"
            ))
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::record::testdata::{assert_identical, assert_prefix, varied_records};

    fn write_file(path: &Path, records: &[TickRecord]) {
        let mut sink = Box::new(CsvSink::create(path).unwrap());
        for r in records {
            sink.write(r).unwrap();
        }
        sink.finish().unwrap();
    }

    #[test]
    fn header_is_the_documented_columns() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("empty.csv");
        write_file(&path, &[]);
        let text = std::fs::read_to_string(&path).unwrap();
        assert_eq!(
            text,
            "side,tick,t,x,y,z,vx,vy,vz,fdx,fdy,fdz,fax,fay,faz,fmx,fmy,fmz,ftx,fty,ftz,\
             spx,spy,spz,aux0,aux1,aux2,aux3,safety,period_error,compute_time\n"
        );
        assert_eq!(read_csv(&path).unwrap(), vec![]);
    }

    #[test]
    fn rows_use_short_round_trip_numbers() {
        let r = TickRecord {
            side: Side::Slave,
            tick: 7,
            t: 0.25,
            position: Vec3::new(-0.0, 1e-300, 1.0),
            safety: 5,
            ..TickRecord::default()
        };
        let mut out = Vec::new();
        write_row(&mut out, &r).unwrap();
        let text = String::from_utf8(out).unwrap();
        assert!(
            text.starts_with("slave,7,0.25,-0.0,1e-300,1.0,0.0,"),
            "{text}"
        );
        assert!(text.ends_with(",5,0.0,0.0\n"), "{text}");
    }

    #[test]
    fn non_finite_values_survive() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("nan.csv");
        let r = TickRecord {
            force_desired: Vec3::new(f64::NAN, f64::INFINITY, f64::NEG_INFINITY),
            ..TickRecord::default()
        };
        write_file(&path, &[r]);
        let back = read_csv(&path).unwrap();
        assert_eq!(back.len(), 1);
        let f = back[0].force_desired;
        assert!(f.x.is_nan());
        assert_eq!((f.y, f.z), (f64::INFINITY, f64::NEG_INFINITY));
    }

    #[test]
    fn truncated_last_line_is_ignored() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("cut.csv");
        let records = varied_records(10);
        write_file(&path, &records);
        let full = std::fs::read(&path).unwrap();
        let newlines: Vec<usize> = full
            .iter()
            .enumerate()
            .filter(|&(_, &b)| b == b'\n')
            .map(|(i, _)| i)
            .collect();
        // Cut at every byte of the last three rows and the start of the file.
        let from = newlines[newlines.len() - 4];
        for cut in (from..=full.len()).chain(newlines[0] + 1..newlines[0] + 40) {
            std::fs::write(&path, &full[..cut]).unwrap();
            let back = read_csv(&path).unwrap();
            let complete_rows = full[..cut].iter().filter(|&&b| b == b'\n').count() - 1;
            assert_eq!(back.len(), complete_rows, "cut at {cut}");
            assert_prefix(&back, &records);
        }
        std::fs::write(&path, &full).unwrap();
        assert_identical(&read_csv(&path).unwrap(), &records);
    }

    #[test]
    fn wrong_header_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bad.csv");
        std::fs::write(&path, "side,tick,time\nmaster,1,0.0\n").unwrap();
        let err = read_csv(&path).unwrap_err();
        assert_eq!(err.kind(), crate::ErrorKind::InvalidArgument);
        let msg = err.to_string();
        assert!(msg.contains("line 1: header"), "{msg}");
        assert!(msg.contains("side,tick,time"), "{msg}");

        std::fs::write(&path, "").unwrap();
        let msg = read_csv(&path).unwrap_err().to_string();
        assert!(msg.contains("no header"), "{msg}");
    }

    #[test]
    fn malformed_rows_name_line_and_column() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bad.csv");
        write_file(&path, &varied_records(3));
        let good = std::fs::read_to_string(&path).unwrap();
        let mut lines: Vec<String> = good.lines().map(str::to_owned).collect();

        // Line 4 (the header is line 1), column 5 (`y`).
        let mut fields: Vec<&str> = lines[3].split(',').collect();
        fields[4] = "1.2.3";
        lines[3] = fields.join(",");
        std::fs::write(&path, lines.join("\n") + "\n").unwrap();
        let msg = read_csv(&path).unwrap_err().to_string();
        assert!(msg.contains("line 4: column 5 (y)"), "{msg}");
        assert!(msg.contains("\"1.2.3\""), "{msg}");

        // A missing column on line 3.
        let mut lines: Vec<String> = good.lines().map(str::to_owned).collect();
        lines[2] = lines[2].rsplit_once(',').unwrap().0.to_owned();
        std::fs::write(&path, lines.join("\n") + "\n").unwrap();
        let msg = read_csv(&path).unwrap_err().to_string();
        assert!(
            msg.contains("line 3: expected 31 columns, found 30"),
            "{msg}"
        );

        // An unknown side on line 2.
        let lines: Vec<String> = good.lines().map(str::to_owned).collect();
        let text = format!(
            "{}\nleft{}\n",
            lines[0],
            &lines[1][lines[1].find(',').unwrap()..]
        );
        std::fs::write(&path, text).unwrap();
        let msg = read_csv(&path).unwrap_err().to_string();
        assert!(msg.contains("line 2: column 1 (side)"), "{msg}");
    }
}
