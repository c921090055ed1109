//! The fused long table ([`deckwatch_proto::fused`]) as a Parquet file:
//! the same rows and column names as `tires.csv`
//! ([`FUSED_HEADER`]), typed, for analysis outside the aggregator.
//!
//! # Schema
//!
//! | column | Parquet type | pyarrow | |
//! |---|---|---|---|
//! | `time_ns` | INT64 | int64 | GPS UTC, ns |
//! | `vehicle` | INT64, INTEGER(64, unsigned) | uint64 | the aggregator's vehicle id |
//! | `class` | BYTE_ARRAY, STRING | string | the detector's class name |
//! | `axle` | INT32, INTEGER(32, unsigned) | uint32 | 0 at the front in the direction of travel |
//! | `side` | BYTE_ARRAY, STRING | string | `N` (+Y) or `S` (−Y) |
//! | `x_m`, `y_m` | DOUBLE | double | the fused point, m |
//! | `sigma_x_m`, `sigma_y_m` | DOUBLE | double | its 1σ, m |
//!
//! Every column is REQUIRED (no nulls). The file's key-value metadata
//! (in the footer) has `format` = `deckwatch-fused` and `version` = `1.0`;
//! there is no `ARROW:schema` entry: Arrow readers derive their schema
//! from Parquet's (as in the table; pyarrow shows the file's key-values as
//! the table schema's metadata too). Pages are Snappy compressed, row
//! groups hold at most 65 536 rows. A file is written under a `.tmp`
//! name and renamed into place, so a reader never sees half a file.
//!
//! Written and read with parquet's own column writers and readers, not
//! through Arrow (its `arrow` feature is most of parquet's compile time).
//!
//! # From Python
//!
//! ```python
//! import pyarrow.parquet as pq
//! pq.read_metadata("passages/vehicle-3.parquet").metadata[b"format"]  # b"deckwatch-fused"
//! pq.read_metadata("passages/vehicle-3.parquet").metadata[b"version"]  # b"1.0"
//! df = pq.read_table("passages/vehicle-3.parquet").to_pandas()
//! ```

use std::ffi::OsString;
use std::fs::File;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::{bail, Context};
use deckwatch_proto::fused::{FusedRecord, FUSED_HEADER};
use parquet::basic::{
    Compression, ConvertedType, IntType, LogicalType, Repetition, Type as PhysicalType,
};
use parquet::column::reader::get_typed_column_reader;
use parquet::data_type::{ByteArray, ByteArrayType, DataType, DoubleType, Int32Type, Int64Type};
use parquet::file::metadata::KeyValue;
use parquet::file::properties::WriterProperties;
use parquet::file::reader::{FileReader, RowGroupReader, SerializedFileReader};
use parquet::file::writer::{SerializedFileWriter, SerializedRowGroupWriter};
use parquet::schema::types::{ColumnDescriptor, SchemaDescriptor, Type, TypePtr};

/// The `format` key-value of every file written here.
pub const FORMAT: &str = "deckwatch-fused";
/// The `version` key-value: the major changes when a column changes
/// meaning or type, the minor when one is added.
pub const FORMAT_VERSION: &str = "1.0";

/// Rows per row group: each is built in memory, column by column, before
/// it is written.
const GROUP_ROWS: usize = 64 * 1024;

/// A column's type, as pyarrow would name it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Int64,
    UInt64,
    String,
    UInt32,
    Double,
}

/// The column types, in [`FUSED_HEADER`]'s order.
const KINDS: [Kind; 9] = [
    Kind::Int64,
    Kind::UInt64,
    Kind::String,
    Kind::UInt32,
    Kind::String,
    Kind::Double,
    Kind::Double,
    Kind::Double,
    Kind::Double,
];

impl Kind {
    fn physical(self) -> PhysicalType {
        match self {
            Kind::Int64 | Kind::UInt64 => PhysicalType::INT64,
            Kind::String => PhysicalType::BYTE_ARRAY,
            Kind::UInt32 => PhysicalType::INT32,
            Kind::Double => PhysicalType::DOUBLE,
        }
    }

    /// The logical type written (none for a plain INT64 or DOUBLE).
    fn logical(self) -> Option<LogicalType> {
        match self {
            Kind::Int64 | Kind::Double => None,
            Kind::UInt64 => Some(LogicalType::integer(64, false)),
            Kind::String => Some(LogicalType::String),
            Kind::UInt32 => Some(LogicalType::integer(32, false)),
        }
    }

    /// The (legacy) converted type that means the same as [`Self::logical`].
    fn converted(self) -> ConvertedType {
        match self {
            Kind::Int64 | Kind::Double => ConvertedType::NONE,
            Kind::UInt64 => ConvertedType::UINT_64,
            Kind::String => ConvertedType::UTF8,
            Kind::UInt32 => ConvertedType::UINT_32,
        }
    }

    /// Whether column `c` reads as this kind: the physical type, and the
    /// logical type or, in a file that has none, the converted type. A
    /// signed INTEGER(64) is a plain INT64.
    fn matches(self, c: &ColumnDescriptor) -> bool {
        if c.physical_type() != self.physical() {
            return false;
        }
        match (c.logical_type_ref(), self) {
            (
                Some(LogicalType::Integer(IntType {
                    bit_width: 64,
                    is_signed: true,
                })),
                Kind::Int64,
            ) => true,
            (Some(l), _) => self.logical().as_ref() == Some(l),
            (None, Kind::Int64) => {
                matches!(
                    c.converted_type(),
                    ConvertedType::NONE | ConvertedType::INT_64
                )
            }
            (None, _) => c.converted_type() == self.converted(),
        }
    }
}

/// A physical type with its logical (or converted) type, for messages.
fn describe(
    physical: PhysicalType,
    logical: Option<&LogicalType>,
    converted: ConvertedType,
) -> String {
    let annotation = match logical {
        Some(LogicalType::Integer(IntType {
            bit_width,
            is_signed,
        })) => {
            let sign = if *is_signed { "signed" } else { "unsigned" };
            format!(" INTEGER({bit_width}, {sign})")
        }
        Some(LogicalType::String) => " STRING".to_string(),
        Some(l) => format!(" {l:?}"),
        None if converted != ConvertedType::NONE => format!(" {converted}"),
        None => String::new(),
    };
    format!("{physical}{annotation}")
}

/// The `format` and `version` key-values.
fn metadata() -> Vec<KeyValue> {
    vec![
        KeyValue::new("format".into(), FORMAT.to_string()),
        KeyValue::new("version".into(), FORMAT_VERSION.to_string()),
    ]
}

/// The Parquet schema: [`FUSED_HEADER`] with [`KINDS`], all REQUIRED.
fn schema() -> parquet::errors::Result<TypePtr> {
    let fields = FUSED_HEADER
        .iter()
        .zip(KINDS)
        .map(|(name, k)| {
            Type::primitive_type_builder(name, k.physical())
                .with_repetition(Repetition::REQUIRED)
                .with_logical_type(k.logical())
                .build()
                .map(Arc::new)
        })
        .collect::<parquet::errors::Result<Vec<_>>>()?;
    Ok(Arc::new(
        Type::group_type_builder("schema")
            .with_fields(fields)
            .build()?,
    ))
}

/// `path` with `.tmp` appended to its file name.
fn tmp_path(path: &Path) -> PathBuf {
    let mut s = OsString::from(path.as_os_str());
    s.push(".tmp");
    PathBuf::from(s)
}

/// Writes `records` to `path` (replacing it) as described in the module
/// doc. An empty slice gives a valid file with the schema and no rows.
pub fn write_fused_parquet(path: &Path, records: &[FusedRecord]) -> anyhow::Result<()> {
    let tmp = tmp_path(path);
    let written = write_to(&tmp, records).and_then(|()| Ok(std::fs::rename(&tmp, path)?));
    if written.is_err() {
        // Best effort: the error that matters is the one returned.
        let _ = std::fs::remove_file(&tmp);
    }
    written.with_context(|| format!("writing {}", path.display()))
}

fn write_to(tmp: &Path, records: &[FusedRecord]) -> anyhow::Result<()> {
    let props = WriterProperties::builder()
        .set_compression(Compression::SNAPPY)
        .set_max_row_group_row_count(Some(GROUP_ROWS))
        .set_key_value_metadata(Some(metadata()))
        .build();
    let file = File::create(tmp)?;
    let mut w = SerializedFileWriter::new(file, schema()?, Arc::new(props))?;
    for rows in records.chunks(GROUP_ROWS) {
        let mut g = w.next_row_group()?;
        let str = |s: &str| ByteArray::from(s);
        write_column::<Int64Type>(&mut g, rows, |r| r.time_ns)?;
        // Unsigned values are stored as their bits in the signed type.
        write_column::<Int64Type>(&mut g, rows, |r| r.vehicle as i64)?;
        write_column::<ByteArrayType>(&mut g, rows, |r| str(&r.class))?;
        write_column::<Int32Type>(&mut g, rows, |r| r.axle as i32)?;
        write_column::<ByteArrayType>(&mut g, rows, |r| str(r.side.as_str()))?;
        write_column::<DoubleType>(&mut g, rows, |r| r.x)?;
        write_column::<DoubleType>(&mut g, rows, |r| r.y)?;
        write_column::<DoubleType>(&mut g, rows, |r| r.sigma_x)?;
        write_column::<DoubleType>(&mut g, rows, |r| r.sigma_y)?;
        g.close()?;
    }
    // `into_inner` writes the footer; the data is on disk before the
    // rename makes it visible.
    w.into_inner()?.sync_all()?;
    Ok(())
}

/// Writes the next column of `g`, of physical type `T`, from `rows`.
fn write_column<T: DataType>(
    g: &mut SerializedRowGroupWriter<'_, File>,
    rows: &[FusedRecord],
    value: impl Fn(&FusedRecord) -> T::T,
) -> anyhow::Result<()> {
    let mut c = g.next_column()?.context("more columns than the schema")?;
    let values: Vec<T::T> = rows.iter().map(value).collect();
    c.typed::<T>().write_batch(&values, None, None)?;
    c.close()?;
    Ok(())
}

/// Reads a file written by [`write_fused_parquet`] (or any Parquet file
/// with the same column names and types, in the same order; an OPTIONAL
/// column is read if it has no nulls).
pub fn read_fused_parquet(path: &Path) -> anyhow::Result<Vec<FusedRecord>> {
    read_from(path).with_context(|| format!("reading {}", path.display()))
}

/// Checks that `s` has [`FUSED_HEADER`]'s columns with [`KINDS`].
fn check_schema(s: &SchemaDescriptor) -> anyhow::Result<()> {
    let fields = s.root_schema().get_fields();
    if fields.len() != FUSED_HEADER.len() {
        let names: Vec<&str> = fields.iter().map(|f| f.name()).collect();
        bail!(
            "{} columns ({}), expected {} ({})",
            names.len(),
            names.join(","),
            FUSED_HEADER.len(),
            FUSED_HEADER.join(",")
        );
    }
    for (f, name) in fields.iter().zip(FUSED_HEADER) {
        if f.name() != name {
            bail!("column \"{}\" where \"{name}\" was expected", f.name());
        }
        if !f.is_primitive() {
            bail!("column {name} is a group, expected a primitive column");
        }
    }
    // All fields are primitive: leaf column i is field i.
    for (i, (name, k)) in FUSED_HEADER.iter().zip(KINDS).enumerate() {
        let c = s.column(i);
        if !k.matches(&c) {
            bail!(
                "column {name} is {}, expected {}",
                describe(c.physical_type(), c.logical_type_ref(), c.converted_type()),
                describe(k.physical(), k.logical().as_ref(), ConvertedType::NONE)
            );
        }
        if c.max_rep_level() > 0 {
            bail!("column {name} is repeated");
        }
    }
    Ok(())
}

fn read_from(path: &Path) -> anyhow::Result<Vec<FusedRecord>> {
    let reader = SerializedFileReader::new(File::open(path)?)?;
    check_schema(reader.metadata().file_metadata().schema_descr())?;
    let mut out = Vec::new();
    for i in 0..reader.num_row_groups() {
        let g = reader.get_row_group(i)?;
        let rows = usize::try_from(g.metadata().num_rows())
            .with_context(|| format!("row group {i} has a negative row count"))?;
        let time_ns = read_column::<Int64Type>(&*g, 0, rows)?;
        let vehicle = read_column::<Int64Type>(&*g, 1, rows)?;
        let class = read_column::<ByteArrayType>(&*g, 2, rows)?;
        let axle = read_column::<Int32Type>(&*g, 3, rows)?;
        let side = read_column::<ByteArrayType>(&*g, 4, rows)?;
        let x = read_column::<DoubleType>(&*g, 5, rows)?;
        let y = read_column::<DoubleType>(&*g, 6, rows)?;
        let sigma_x = read_column::<DoubleType>(&*g, 7, rows)?;
        let sigma_y = read_column::<DoubleType>(&*g, 8, rows)?;
        out.reserve(rows);
        for j in 0..rows {
            let row = out.len();
            let text = |c: &[ByteArray], col: usize| -> anyhow::Result<String> {
                c[j].as_utf8()
                    .map(str::to_string)
                    .map_err(|e| anyhow::anyhow!("row {row}: column {}: {e}", FUSED_HEADER[col]))
            };
            let side = text(&side, 4)?
                .parse()
                .map_err(|e: String| anyhow::anyhow!("row {row}: {e}"))?;
            out.push(FusedRecord {
                time_ns: time_ns[j],
                vehicle: vehicle[j] as u64,
                class: text(&class, 2)?,
                axle: axle[j] as u32,
                side,
                x: x[j],
                y: y[j],
                sigma_x: sigma_x[j],
                sigma_y: sigma_y[j],
            });
        }
    }
    Ok(out)
}

/// The `rows` values of column `i` of row group `g`, of physical type
/// `T` (checked by [`check_schema`] already).
fn read_column<T: DataType>(
    g: &dyn RowGroupReader,
    i: usize,
    rows: usize,
) -> anyhow::Result<Vec<T::T>> {
    let name = FUSED_HEADER[i];
    let optional = g.metadata().column(i).column_descr().max_def_level() > 0;
    let mut r = get_typed_column_reader::<T>(g.get_column_reader(i)?);
    // The row count is the file's word: reserve no more than one of our
    // row groups ahead of the data.
    let mut values = Vec::with_capacity(rows.min(GROUP_ROWS));
    let mut def_levels = Vec::new();
    let (read, n_values, _) = r
        .read_records(rows, optional.then_some(&mut def_levels), None, &mut values)
        .with_context(|| format!("column {name}"))?;
    if read != rows {
        bail!("column {name} has {read} rows, its row group {rows}");
    }
    if n_values != rows {
        bail!("column {name} has {} nulls", rows - n_values);
    }
    Ok(values)
}

#[cfg(test)]
mod tests {
    use super::*;
    use deckwatch_proto::Side;
    use parquet::schema::parser::parse_message_type;

    fn rec(time_ns: i64, vehicle: u64, axle: u32, side: Side) -> FusedRecord {
        FusedRecord {
            time_ns,
            vehicle,
            class: if vehicle == 3 { "dump_truck" } else { "car" }.into(),
            axle,
            side,
            x: 31.25 + axle as f64 * 0.1 + time_ns as f64 * 1e-9,
            y: if side == Side::N { 1.0 / 3.0 } else { -1.5 },
            sigma_x: 0.02,
            sigma_y: 0.031_415_926_535_897_93,
        }
    }

    #[test]
    fn round_trips_exactly() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("vehicle-3.parquet");
        let t0 = 1_780_315_200_162_849_002;
        let mut rows = Vec::new();
        for (k, vehicle) in [(0, 3), (1, 3), (0, u64::MAX), (2, 7)] {
            for axle in 0..3 {
                for side in [Side::N, Side::S] {
                    rows.push(rec(t0 + k * 50_000_000, vehicle, axle, side));
                }
            }
        }
        rows[0].time_ns = i64::MIN;
        rows[1].x = -0.0;
        rows[2].axle = u32::MAX;
        write_fused_parquet(&p, &rows).unwrap();
        assert!(!tmp_path(&p).exists());
        let back = read_fused_parquet(&p).unwrap();
        assert_eq!(back, rows);
        assert!(back[1].x.is_sign_negative());
        // Rewriting replaces the file.
        write_fused_parquet(&p, &rows[..2]).unwrap();
        assert_eq!(read_fused_parquet(&p).unwrap(), rows[..2]);
    }

    #[test]
    fn long_table_is_split_into_row_groups() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("long.parquet");
        let rows: Vec<FusedRecord> = (0..2 * GROUP_ROWS as i64 + 1)
            .map(|i| rec(i * 20_000_000, (i / 8) as u64, (i % 4) as u32, Side::N))
            .collect();
        write_fused_parquet(&p, &rows).unwrap();
        let r = SerializedFileReader::new(File::open(&p).unwrap()).unwrap();
        let sizes: Vec<i64> = r
            .metadata()
            .row_groups()
            .iter()
            .map(|g| g.num_rows())
            .collect();
        let g = GROUP_ROWS as i64;
        assert_eq!(sizes, [g, g, 1]);
        assert_eq!(read_fused_parquet(&p).unwrap(), rows);
    }

    #[test]
    fn empty_table_is_a_valid_file() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("empty.parquet");
        write_fused_parquet(&p, &[]).unwrap();
        assert!(std::fs::metadata(&p).unwrap().len() > 0);
        assert!(read_fused_parquet(&p).unwrap().is_empty());
    }

    #[test]
    fn metadata_and_schema_are_written() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("v.parquet");
        write_fused_parquet(&p, &[rec(1, 1, 0, Side::N)]).unwrap();
        let r = SerializedFileReader::new(File::open(&p).unwrap()).unwrap();
        let m = r.metadata();
        let kv = m.file_metadata().key_value_metadata().unwrap();
        let get = |k: &str| {
            kv.iter()
                .find(|e| e.key == k)
                .and_then(|e| e.value.as_deref())
        };
        assert_eq!(get("format"), Some(FORMAT));
        assert_eq!(get("version"), Some(FORMAT_VERSION));
        assert_eq!(kv.len(), 2, "{kv:?}");
        assert_eq!(m.file_metadata().schema(), &*schema().unwrap());
        // What pyarrow maps to int64, uint64, string, uint32, string, double×4.
        let expected = parse_message_type(
            "message schema {
                REQUIRED INT64 time_ns;
                REQUIRED INT64 vehicle (INTEGER(64, false));
                REQUIRED BYTE_ARRAY class (STRING);
                REQUIRED INT32 axle (INTEGER(32, false));
                REQUIRED BYTE_ARRAY side (STRING);
                REQUIRED DOUBLE x_m;
                REQUIRED DOUBLE y_m;
                REQUIRED DOUBLE sigma_x_m;
                REQUIRED DOUBLE sigma_y_m;
            }",
        )
        .unwrap();
        assert_eq!(m.file_metadata().schema(), &expected);
        for c in m.row_group(0).columns() {
            assert_eq!(c.compression(), Compression::SNAPPY, "{}", c.column_path());
        }
    }

    #[test]
    fn not_parquet_names_the_file() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("tires.csv");
        std::fs::write(&p, FUSED_HEADER.join(",") + "\n").unwrap();
        let e = format!("{:#}", read_fused_parquet(&p).unwrap_err());
        assert!(e.contains("tires.csv"), "{e}");
        let missing = d.path().join("missing.parquet");
        let e = format!("{:#}", read_fused_parquet(&missing).unwrap_err());
        assert!(e.contains("missing.parquet"), "{e}");
    }

    /// The schema with `axle` declared as `axle` (none if empty).
    fn message(axle: &str) -> String {
        let columns = [
            "REQUIRED INT64 time_ns",
            "REQUIRED INT64 vehicle (INTEGER(64, false))",
            "REQUIRED BYTE_ARRAY class (STRING)",
            axle,
            "REQUIRED BYTE_ARRAY side (STRING)",
            "REQUIRED DOUBLE x_m",
            "REQUIRED DOUBLE y_m",
            "REQUIRED DOUBLE sigma_x_m",
            "REQUIRED DOUBLE sigma_y_m",
        ];
        let columns: Vec<String> = columns
            .iter()
            .filter(|c| !c.is_empty())
            .map(|c| format!("{c};"))
            .collect();
        format!("message schema {{ {} }}", columns.join(" "))
    }

    /// Writes a file with the schema [`message`]`(axle)` and one row, or
    /// none; `axle` (INT32) is null in it if `def_levels` say so.
    fn write_other(p: &Path, axle: &str, rows: usize, def_levels: Option<&[i16]>) {
        use parquet::column::writer::ColumnWriter;
        let s = Arc::new(parse_message_type(&message(axle)).unwrap());
        let f = File::create(p).unwrap();
        let mut w = SerializedFileWriter::new(f, s, Default::default()).unwrap();
        if rows > 0 {
            let mut g = w.next_row_group().unwrap();
            while let Some(mut c) = g.next_column().unwrap() {
                match c.untyped() {
                    ColumnWriter::Int64ColumnWriter(c) => c.write_batch(&[7], None, None),
                    ColumnWriter::Int32ColumnWriter(c) => {
                        let n = def_levels.map_or(1, |d| d.iter().filter(|&&l| l > 0).count());
                        c.write_batch(&[2][..n], def_levels, None)
                    }
                    ColumnWriter::ByteArrayColumnWriter(c) => {
                        c.write_batch(&[ByteArray::from("N")], None, None)
                    }
                    ColumnWriter::DoubleColumnWriter(c) => c.write_batch(&[0.5], None, None),
                    _ => unreachable!(),
                }
                .unwrap();
                c.close().unwrap();
            }
            g.close().unwrap();
        }
        w.close().unwrap();
    }

    #[test]
    fn wrong_column_names_the_file_and_the_column() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("other.parquet");
        for axle in [
            "REQUIRED INT64 axle",
            "REQUIRED INT32 axle",
            "REQUIRED INT32 axle (INTEGER(32, true))",
            "REPEATED INT32 axle (INTEGER(32, false))",
            "REQUIRED INT32 wheel (INTEGER(32, false))",
        ] {
            write_other(&p, axle, 0, None);
            let e = format!("{:#}", read_fused_parquet(&p).unwrap_err());
            assert!(e.contains("other.parquet") && e.contains("axle"), "{e}");
        }
        write_other(&p, "", 0, None);
        let e = format!("{:#}", read_fused_parquet(&p).unwrap_err());
        assert!(
            e.contains("other.parquet") && e.contains("8 columns"),
            "{e}"
        );
    }

    #[test]
    fn optional_columns_are_read_without_nulls() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("other.parquet");
        // OPTIONAL, and the legacy UINT_32 without a logical type.
        let axle = "OPTIONAL INT32 axle (UINT_32)";
        write_other(&p, axle, 1, Some(&[1]));
        let back = read_fused_parquet(&p).unwrap();
        assert_eq!((back.len(), back[0].axle, back[0].side), (1, 2, Side::N));
        write_other(&p, axle, 1, Some(&[0]));
        let e = format!("{:#}", read_fused_parquet(&p).unwrap_err());
        assert!(
            e.contains("other.parquet") && e.contains("axle has 1 nulls"),
            "{e}"
        );
    }

    #[test]
    fn unwritable_path_names_the_file() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("no-such-dir").join("v.parquet");
        let e = format!("{:#}", write_fused_parquet(&p, &[]).unwrap_err());
        assert!(e.contains("writing") && e.contains("v.parquet"), "{e}");
    }
}
