//! The aggregator's output: fused tire points, as a long table
//! (`tires.csv`), one line per output time, vehicle and tire:
//! `time_ns,vehicle,class,axle,side,x_m,y_m,sigma_x_m,sigma_y_m`.
//!
//! `time_ns` is GPS UTC; `vehicle` the aggregator's vehicle id; `class` the
//! detector's class name; `axle` from 0 at the front in the direction of
//! travel; `side` N (+Y) or S (−Y); `sigma_*` the 1σ of the fused point.
//! Same conventions as the ground-truth long table (`truth`), so that an
//! output is scored against the truth line by line.

use std::io::Write;
use std::path::{Path, PathBuf};

use crate::csvio::{self, Fields};
use crate::{ProtoError, Side};

/// One line of the fused long table.
#[derive(Debug, Clone, PartialEq)]
pub struct FusedRecord {
    pub time_ns: i64,
    pub vehicle: u64,
    pub class: String,
    pub axle: u32,
    pub side: Side,
    pub x: f64,
    pub y: f64,
    pub sigma_x: f64,
    pub sigma_y: f64,
}

pub const FUSED_HEADER: [&str; 9] = [
    "time_ns",
    "vehicle",
    "class",
    "axle",
    "side",
    "x_m",
    "y_m",
    "sigma_x_m",
    "sigma_y_m",
];

fn parse_fused(f: &Fields<'_>) -> Result<FusedRecord, String> {
    let class = f.str(2).to_string();
    if class.is_empty() || class.contains(',') {
        return Err(format!("class \"{class}\" is empty or has a comma"));
    }
    let sigma = |i: usize| -> Result<f64, String> {
        let v = f.finite(i)?;
        if v < 0.0 {
            return Err(format!("{} {v} is negative", FUSED_HEADER[i]));
        }
        Ok(v)
    };
    Ok(FusedRecord {
        time_ns: f.get(0)?,
        vehicle: f.get(1)?,
        class,
        axle: f.get(3)?,
        side: f.str(4).parse()?,
        x: f.finite(5)?,
        y: f.finite(6)?,
        sigma_x: sigma(7)?,
        sigma_y: sigma(8)?,
    })
}

fn write_line(w: &mut dyn Write, r: &FusedRecord) -> std::io::Result<()> {
    writeln!(
        w,
        "{},{},{},{},{},{:.6},{:.6},{:.6},{:.6}",
        r.time_ns, r.vehicle, r.class, r.axle, r.side, r.x, r.y, r.sigma_x, r.sigma_y
    )
}

pub fn write_fused(path: &Path, records: &[FusedRecord]) -> Result<(), ProtoError> {
    csvio::write_rows(path, &FUSED_HEADER, records, write_line)
}

/// A fused table written as results come: the header at creation, then
/// each batch appended and flushed, so a stop loses nothing written.
pub struct FusedWriter {
    path: PathBuf,
    file: std::io::BufWriter<std::fs::File>,
}

impl FusedWriter {
    pub fn create(path: &Path) -> Result<Self, ProtoError> {
        let err = |e| ProtoError::io(path, e);
        let mut file = std::io::BufWriter::new(std::fs::File::create(path).map_err(err)?);
        writeln!(file, "{}", FUSED_HEADER.join(",")).map_err(err)?;
        file.flush().map_err(err)?;
        Ok(Self {
            path: path.to_path_buf(),
            file,
        })
    }

    pub fn append(&mut self, records: &[FusedRecord]) -> Result<(), ProtoError> {
        for r in records {
            write_line(&mut self.file, r).map_err(|e| ProtoError::io(&self.path, e))?;
        }
        self.file.flush().map_err(|e| ProtoError::io(&self.path, e))
    }
}

pub fn read_fused(path: &Path) -> Result<Vec<FusedRecord>, ProtoError> {
    csvio::read_all(path, &FUSED_HEADER, parse_fused)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trips_and_names_bad_lines() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("tires.csv");
        let rows = vec![FusedRecord {
            time_ns: 1_780_315_200_162_849_002,
            vehicle: 3,
            class: "dump_truck".into(),
            axle: 2,
            side: Side::S,
            x: 31.25,
            y: -1.5,
            sigma_x: 0.02,
            sigma_y: 0.03,
        }];
        write_fused(&p, &rows).unwrap();
        assert_eq!(read_fused(&p).unwrap(), rows);
        let mut w = FusedWriter::create(&p).unwrap();
        w.append(&rows).unwrap();
        w.append(&rows).unwrap();
        assert_eq!(read_fused(&p).unwrap().len(), 2);
        let text = std::fs::read_to_string(&p).unwrap();
        std::fs::write(&p, text.replace(",S,", ",W,")).unwrap();
        let e = read_fused(&p).unwrap_err().to_string();
        assert!(e.contains("tires.csv:2"), "{e}");
    }
}
