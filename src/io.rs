//! Reading demonstrations and writing trajectories as CSV.
//!
//! A demonstration file has the header `t,y1,…,yD`, optionally followed by `yd1,…,ydD`
//! (velocities) and then `ydd1,…,yddD` (accelerations). Missing derivatives come from the
//! second-order finite differences of [`direx_policies::derivative`]. A trajectory file
//! written by [`write_plan_csv`] has the header `t,y1..yD,yd1..ydD,ydd1..yddD`.

use direx_core::Plan;
use direx_core::validate::Num;
use direx_policies::limits::{MAX_FILE_BYTES, echo};
use direx_policies::pose::POSE_COLUMNS;
use direx_policies::{Demo, PolicyError, PoseDemo, Quat};
use nalgebra::DMatrix;
use std::fmt;
use std::io::{Read, Write};
use std::path::Path;

/// A malformed input file: which file, and where in it when that is known.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct InputError {
    /// The file's name as given.
    pub file: String,
    /// 1-based line number (the header is row 1), when the problem is in one row.
    pub row: Option<usize>,
    /// The column's header name, when the problem is in one column.
    pub column: Option<String>,
    /// What is wrong.
    pub message: String,
}

impl fmt::Display for InputError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.file)?;
        if let Some(r) = self.row {
            write!(f, ": row {r}")?;
        }
        if let Some(c) = &self.column {
            write!(f, ", column {c}")?;
        }
        write!(f, ": {}", self.message)
    }
}

impl std::error::Error for InputError {}

impl InputError {
    fn new(
        file: &str,
        row: Option<usize>,
        column: Option<&str>,
        message: impl Into<String>,
    ) -> Self {
        Self {
            file: file.to_owned(),
            row,
            column: column.map(str::to_owned),
            message: message.into(),
        }
    }
}

/// Reads a demonstration CSV file (see the module docs) through [`read_input`].
pub fn read_demo_csv(path: &Path) -> Result<Demo, InputError> {
    let text = read_input(path, MAX_FILE_BYTES)?;
    parse_demo_csv(&text, &path.display().to_string())
}

/// The first columns of a pose demonstration.
pub const POSE_HEADER: [&str; 8] = ["t", "x", "y", "z", "qw", "qx", "qy", "qz"];

/// The optional velocity columns of a pose demonstration.
pub const POSE_VELOCITY: [&str; 6] = ["vx", "vy", "vz", "wx", "wy", "wz"];

/// The optional acceleration columns of a pose demonstration.
pub const POSE_ACCELERATION: [&str; 6] = ["ax", "ay", "az", "dwx", "dwy", "dwz"];

/// A demonstration of either kind.
#[derive(Debug, Clone, PartialEq)]
pub enum AnyDemo {
    /// Per-DOF positions (`t,y1..yD…`).
    Joint(Demo),
    /// Cartesian poses (`t,x,y,z,qw,qx,qy,qz…`).
    Pose(PoseDemo),
}

/// Reads a demonstration CSV of either kind, told apart by its header.
pub fn read_any_demo_csv(path: &Path) -> Result<AnyDemo, InputError> {
    let text = read_input(path, MAX_FILE_BYTES)?;
    let file = path.display().to_string();
    if is_pose_csv(&text) {
        parse_pose_csv(&text, &file).map(AnyDemo::Pose)
    } else {
        parse_demo_csv(&text, &file).map(AnyDemo::Joint)
    }
}

/// Whether the CSV text's first line starts with the pose header.
pub fn is_pose_csv(text: &str) -> bool {
    let first = text.lines().next().unwrap_or("");
    let fields: Vec<&str> = first.split(',').map(str::trim).collect();
    fields.len() >= POSE_HEADER.len() && fields[..POSE_HEADER.len()] == POSE_HEADER
}

/// Parses a pose demonstration CSV (see the module docs); `file` names it in errors.
pub fn parse_pose_csv(text: &str, file: &str) -> Result<PoseDemo, InputError> {
    let table = parse_numbers_csv(text, file)?;
    let header = table.header.unwrap_or_default();
    let mut expected: Vec<&str> = POSE_HEADER.to_vec();
    let derivatives = match header.len() {
        8 => 0,
        14 => 1,
        20 => 2,
        n => {
            return Err(InputError::new(
                file,
                Some(1),
                None,
                format!(
                    "{n} columns; a pose demonstration has 8, 14 or 20 (t,x,y,z,qw,qx,qy,qz[,vx,vy,vz,wx,wy,wz[,ax,ay,az,dwx,dwy,dwz]])"
                ),
            ));
        }
    };
    if derivatives >= 1 {
        expected.extend(POSE_VELOCITY);
    }
    if derivatives == 2 {
        expected.extend(POSE_ACCELERATION);
    }
    if let Some(c) = (0..expected.len()).find(|&c| header[c] != expected[c]) {
        return Err(InputError::new(
            file,
            Some(1),
            Some(&header[c]),
            format!("expected column `{}` here", expected[c]),
        ));
    }
    let rows = &table.rows;
    if rows.len() < 2 {
        return Err(InputError::new(
            file,
            None,
            None,
            format!("{} data rows; a demonstration needs at least 2", rows.len()),
        ));
    }
    let n = rows.len();
    let t: Vec<f64> = rows.iter().map(|r| r[0]).collect();
    let block = |first: usize, cols: usize| DMatrix::from_fn(n, cols, |k, j| rows[k][first + j]);
    let q: Vec<Quat> = rows.iter().map(|r| [r[4], r[5], r[6], r[7]]).collect();
    let to_input = |e: PolicyError| InputError::new(file, None, None, e.to_string());
    if derivatives == 0 {
        return PoseDemo::from_poses(t, block(1, 3), &q).map_err(to_input);
    }
    let position = block(1, 3);
    let (v, w) = (block(8, 3), block(11, 3));
    let (a, wd) = if derivatives == 2 {
        (block(14, 3), block(17, 3))
    } else {
        check_rows(file, &t)?;
        (
            direx_policies::derivative(&t, &v),
            direx_policies::derivative(&t, &w),
        )
    };
    let demo = Demo::new(t, position, v, a).map_err(to_input)?;
    PoseDemo::new(demo, &q, w, wd).map_err(to_input)
}

/// Sample times that strictly increase, or the error naming the first that does not.
fn check_rows(file: &str, t: &[f64]) -> Result<(), InputError> {
    direx_policies::check_time(t).map_err(|e| InputError::new(file, None, Some("t"), e.to_string()))
}

/// Writes a pose plan (7 columns, see [`direx_policies::pose`]) as CSV
/// `t,x,y,z,qw,qx,qy,qz,vx,vy,vz,wx,wy,wz,ax,ay,az,dwx,dwy,dwz`: position, orientation,
/// velocity, angular velocity, acceleration and angular acceleration.
pub fn write_pose_plan_csv(plan: &Plan, mut out: impl Write) -> std::io::Result<()> {
    let (_, omega, omega_dot) = direx_policies::pose::angular(plan)
        .map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidData, e.to_string()))?;
    let mut header: Vec<&str> = vec!["t"];
    header.extend(POSE_COLUMNS);
    header.extend(POSE_VELOCITY);
    header.extend(POSE_ACCELERATION);
    writeln!(out, "{}", header.join(","))?;
    for k in 0..plan.len() {
        let mut row = vec![plan.time[k].to_string()];
        row.extend((0..7).map(|j| plan.position[(k, j)].to_string()));
        row.extend((0..3).map(|j| plan.velocity[(k, j)].to_string()));
        row.extend((0..3).map(|j| omega[(k, j)].to_string()));
        row.extend((0..3).map(|j| plan.acceleration[(k, j)].to_string()));
        row.extend((0..3).map(|j| omega_dot[(k, j)].to_string()));
        writeln!(out, "{}", row.join(","))?;
    }
    Ok(())
}

/// Reads the UTF-8 text input `path` (`-` is standard input) of at most `cap` bytes,
/// without a byte order mark: what every file direx reads goes through.
///
/// The cap is enforced while reading, not from the file's reported size, so `/dev/zero`
/// or an endless pipe on standard input ends with an error naming the cap. A path must
/// name a regular file (a symbolic link to one is fine): a FIFO, a device or a directory
/// is refused before anything is read, and a FIFO is opened without blocking on a writer.
pub fn read_input(path: &Path, cap: u64) -> Result<String, InputError> {
    let stdin = path == Path::new("-");
    let name = if stdin {
        "stdin".to_owned()
    } else {
        path.display().to_string()
    };
    let fail = |message: String| InputError::new(&name, None, None, message);
    let mut bytes = Vec::new();
    let read = |reader: &mut dyn std::io::Read, bytes: &mut Vec<u8>| {
        reader
            .take(cap.saturating_add(1))
            .read_to_end(bytes)
            .map_err(|e| fail(format!("cannot read: {e}")))
    };
    let too_big = || fail(format!("more than the {cap} bytes this input may have"));
    if stdin {
        read(&mut std::io::stdin().lock(), &mut bytes)?;
    } else {
        let (mut file, len) = open_regular(path).map_err(&fail)?;
        if len > cap {
            return Err(too_big());
        }
        read(&mut file, &mut bytes)?;
    }
    if bytes.len() as u64 > cap {
        return Err(too_big());
    }
    let body = bytes.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(&bytes);
    match std::str::from_utf8(body) {
        Ok(text) => Ok(text.to_owned()),
        Err(e) => Err(fail(format!(
            "not UTF-8 text (invalid byte at offset {})",
            bytes.len() - body.len() + e.valid_up_to()
        ))),
    }
}

/// `path` opened for reading, and its size, if it is a regular file; otherwise why not.
fn open_regular(path: &Path) -> Result<(std::fs::File, u64), String> {
    let kind = |meta: &std::fs::Metadata| {
        let t = meta.file_type();
        if t.is_dir() {
            "a directory"
        } else if is_fifo(&t) {
            "a FIFO"
        } else {
            "not a regular file (a device or socket)"
        }
    };
    let meta = std::fs::metadata(path).map_err(|e| format!("cannot read: {e}"))?;
    if !meta.is_file() {
        return Err(format!("cannot read: {}", kind(&meta)));
    }
    let mut options = std::fs::OpenOptions::new();
    options.read(true);
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt;
        // Should the path become a FIFO after the check, opening it does not wait for a
        // writer; the second check below then refuses it.
        options.custom_flags(libc::O_NONBLOCK);
    }
    let file = options
        .open(path)
        .map_err(|e| format!("cannot read: {e}"))?;
    let meta = file.metadata().map_err(|e| format!("cannot read: {e}"))?;
    if !meta.is_file() {
        return Err(format!("cannot read: {}", kind(&meta)));
    }
    Ok((file, meta.len()))
}

#[cfg(unix)]
fn is_fifo(t: &std::fs::FileType) -> bool {
    std::os::unix::fs::FileTypeExt::is_fifo(t)
}

#[cfg(not(unix))]
fn is_fifo(_: &std::fs::FileType) -> bool {
    false
}

/// Which derivative columns a header declares.
fn layout(header: &[String], file: &str) -> Result<(usize, bool, bool), InputError> {
    let bad = |col: Option<&str>, msg: String| InputError::new(file, Some(1), col, msg);
    if header.first().map(String::as_str) != Some("t") {
        return Err(bad(
            header.first().map(String::as_str),
            "the first column must be `t`".into(),
        ));
    }
    let d = header[1..]
        .iter()
        .take_while(|h| h.starts_with('y') && !h.starts_with("yd"))
        .count();
    if d == 0 {
        return Err(bad(None, "no position columns `y1`..`yD`".into()));
    }
    let expect: Vec<String> = (1..=d)
        .map(|i| format!("y{i}"))
        .chain((1..=d).map(|i| format!("yd{i}")))
        .chain((1..=d).map(|i| format!("ydd{i}")))
        .collect();
    let rest = &header[1..];
    for (i, h) in rest.iter().enumerate() {
        if i >= expect.len() || *h != expect[i] {
            return Err(bad(
                Some(h),
                format!(
                    "unexpected column (expected {}): header must be t,y1..yD[,yd1..ydD[,ydd1..yddD]]",
                    expect.get(i).map_or("no more columns", String::as_str)
                ),
            ));
        }
    }
    match rest.len() {
        n if n == d => Ok((d, false, false)),
        n if n == 2 * d => Ok((d, true, false)),
        n if n == 3 * d => Ok((d, true, true)),
        n => Err(bad(
            None,
            format!("{n} data columns do not form complete groups of {d}"),
        )),
    }
}

/// Parses a demonstration CSV from text; `file` names it in errors.
pub fn parse_demo_csv(text: &str, file: &str) -> Result<Demo, InputError> {
    let mut reader = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .flexible(true)
        .from_reader(text.as_bytes());
    let header: Vec<String> = reader
        .headers()
        .map_err(|e| InputError::new(file, Some(1), None, e.to_string()))?
        .iter()
        .map(str::to_owned)
        .collect();
    let (d, has_yd, has_ydd) = layout(&header, file)?;
    let cols = header.len();
    let mut t = Vec::new();
    let mut data: Vec<f64> = Vec::new();
    for (k, record) in reader.records().enumerate() {
        let row = k + 2;
        let record = record.map_err(|e| InputError::new(file, Some(row), None, e.to_string()))?;
        if record.len() != cols {
            return Err(InputError::new(
                file,
                Some(row),
                None,
                format!("{} fields, expected {cols}", record.len()),
            ));
        }
        for (c, field) in record.iter().enumerate() {
            let v = finite_field(field, file, row, &header[c])?;
            if c == 0 {
                if let Some(&prev) = t.last()
                    && v <= prev
                {
                    return Err(InputError::new(
                        file,
                        Some(row),
                        Some("t"),
                        format!("time {} does not increase (previous {})", Num(v), Num(prev)),
                    ));
                }
                t.push(v);
            } else {
                data.push(v);
            }
        }
    }
    if t.len() < 2 {
        return Err(InputError::new(
            file,
            None,
            None,
            format!("{} data rows; a demonstration needs at least 2", t.len()),
        ));
    }
    let n = t.len();
    if !(t[n - 1] - t[0]).is_finite() {
        return Err(InputError::new(
            file,
            None,
            Some("t"),
            format!(
                "the time span {} to {} is too large to represent",
                Num(t[0]),
                Num(t[n - 1])
            ),
        ));
    }
    let block = |offset: usize| DMatrix::from_fn(n, d, |k, j| data[k * (cols - 1) + offset + j]);
    let y = block(0);
    let to_input = |e: PolicyError| InputError::new(file, None, None, e.to_string());
    // A derivative by finite differences can overflow where the values are huge; name the
    // row of the file.
    let derived = |m: &DMatrix<f64>, prefix: &str| -> Result<DMatrix<f64>, InputError> {
        let out = direx_policies::derivative(&t, m);
        for k in 0..n {
            if let Some(j) = (0..d).find(|&j| !out[(k, j)].is_finite()) {
                return Err(InputError::new(
                    file,
                    Some(k + 2),
                    Some(&format!("{prefix}{}", j + 1)),
                    "its finite-difference derivative is not finite (values too large for the time step)",
                ));
            }
        }
        Ok(out)
    };
    let (yd, ydd) = match (has_yd, has_ydd) {
        (false, _) => {
            let yd = derived(&y, "y")?;
            let ydd = derived(&yd, "yd")?;
            (yd, ydd)
        }
        (true, false) => {
            let yd = block(d);
            let ydd = derived(&yd, "yd")?;
            (yd, ydd)
        }
        (true, true) => (block(d), block(2 * d)),
    };
    Demo::new(t, y, yd, ydd).map_err(to_input)
}

/// A CSV field as a finite number, or the error naming its file, row and column.
fn finite_field(field: &str, file: &str, row: usize, column: &str) -> Result<f64, InputError> {
    let v: f64 = field.parse().map_err(|_| {
        InputError::new(
            file,
            Some(row),
            Some(column),
            format!("not a number: `{}`", echo(field)),
        )
    })?;
    if !v.is_finite() {
        return Err(InputError::new(
            file,
            Some(row),
            Some(column),
            format!("not finite: {}", echo(field)),
        ));
    }
    Ok(v)
}

/// A CSV file of numbers: its header when the first row is not numeric, and its rows.
#[derive(Debug, Clone, PartialEq)]
pub struct NumberTable {
    /// The header's fields, if the file has one.
    pub header: Option<Vec<String>>,
    /// The rows, all of the same length.
    pub rows: Vec<Vec<f64>>,
}

/// Parses CSV rows of finite numbers (`#` lines are comments, blank lines are skipped, a
/// first row that is not all numbers is the header), naming the file, row and column of a
/// bad value: what `session tell` reads for costs and signals.
pub fn parse_numbers_csv(text: &str, file: &str) -> Result<NumberTable, InputError> {
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(false)
        .trim(csv::Trim::All)
        .flexible(true)
        .comment(Some(b'#'))
        .from_reader(text.as_bytes());
    let mut header: Option<Vec<String>> = None;
    let mut rows: Vec<Vec<f64>> = Vec::new();
    for record in reader.records() {
        let record = record.map_err(|e| InputError::new(file, None, None, e.to_string()))?;
        let row = record.position().map_or(0, |p| p.line() as usize);
        if record.iter().all(str::is_empty) {
            continue;
        }
        if rows.is_empty() && header.is_none() && record.iter().any(|f| f.parse::<f64>().is_err()) {
            header = Some(record.iter().map(str::to_owned).collect());
            continue;
        }
        let mut values = Vec::with_capacity(record.len());
        for (c, field) in record.iter().enumerate() {
            values.push(finite_field(field, file, row, &(c + 1).to_string())?);
        }
        if let Some(first) = rows.first().map(Vec::len)
            && first != values.len()
        {
            return Err(InputError::new(
                file,
                Some(row),
                None,
                format!("{} fields, expected {first}", values.len()),
            ));
        }
        rows.push(values);
    }
    if rows.is_empty() {
        return Err(InputError::new(file, None, None, "no numbers"));
    }
    Ok(NumberTable { header, rows })
}

/// Writes a plan as CSV `t,y1..yD,yd1..ydD,ydd1..yddD`, one row per sample, numbers in
/// Rust's shortest round-trip form.
pub fn write_plan_csv(plan: &Plan, mut out: impl Write) -> std::io::Result<()> {
    let d = plan.dof();
    let mut header = vec!["t".to_owned()];
    for prefix in ["y", "yd", "ydd"] {
        header.extend((1..=d).map(|i| format!("{prefix}{i}")));
    }
    writeln!(out, "{}", header.join(","))?;
    for k in 0..plan.len() {
        let mut row = vec![plan.time[k].to_string()];
        for m in [&plan.position, &plan.velocity, &plan.acceleration] {
            row.extend((0..d).map(|j| m[(k, j)].to_string()));
        }
        writeln!(out, "{}", row.join(","))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_positions_and_full_files() {
        let text = "t,y1,y2\n0,0,1\n0.5,0.5,1.5\n1,1,2\n";
        let demo = parse_demo_csv(text, "a.csv").unwrap();
        assert_eq!(demo.dof(), 2);
        assert_eq!(demo.time(), &[0.0, 0.5, 1.0]);
        let full = "t,y1,yd1,ydd1\n0,0,0,0\n1,1,0,0\n";
        assert_eq!(parse_demo_csv(full, "b.csv").unwrap().dof(), 1);
    }

    #[test]
    fn malformed_files_name_row_and_column() {
        let err = |text: &str| parse_demo_csv(text, "d.csv").unwrap_err().to_string();
        assert_eq!(
            err("t,y1\n0,0\n1,abc\n"),
            "d.csv: row 3, column y1: not a number: `abc`"
        );
        assert_eq!(
            err("t,y1\n0,0\n1,NaN\n"),
            "d.csv: row 3, column y1: not finite: NaN"
        );
        assert_eq!(
            err("t,y1\n0,0\n0,1\n"),
            "d.csv: row 3, column t: time 0 does not increase (previous 0)"
        );
        assert_eq!(err("t,y1\n0,0\n1\n"), "d.csv: row 3: 1 fields, expected 2");
        assert!(err("x,y1\n0,0\n").starts_with("d.csv: row 1, column x:"));
        assert!(err("t,y1,y2,yd1\n0,0,0,0\n").contains("complete groups"));
        assert!(err("t,y1\n0,0\n").contains("at least 2"));
    }
}

/// Why an output file could not be written or moved into place; names the file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum OutputError {
    /// The output directory cannot be created.
    #[error("{}: cannot create: {source}", path.display())]
    CreateDir {
        /// The directory.
        path: std::path::PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The output directory is a file.
    #[error("{}: not a directory", .0.display())]
    NotADirectory(std::path::PathBuf),
    /// An output path without a file name.
    #[error("{}: not a file name", .0.display())]
    NotAFileName(std::path::PathBuf),
    /// Writing the file failed.
    #[error("{}: {source}", path.display())]
    Write {
        /// The file.
        path: std::path::PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// Moving the written file over the old one failed.
    #[error("{}: cannot replace: {source}", path.display())]
    Replace {
        /// The file.
        path: std::path::PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
}

/// The one-line message the command line prints.
impl From<OutputError> for String {
    fn from(e: OutputError) -> Self {
        e.to_string()
    }
}

/// Output files written next to their final place and moved there only once every one of
/// them was written, so a failure leaves the previous outputs as they were (a rename within
/// one directory replaces a file atomically).
///
/// Each staging file is created exclusively (`O_CREAT | O_EXCL`) under an unpredictable
/// name `.direx-<random>-<name>`, so a planted file or symbolic link is never written
/// through. Dropping an uncommitted `Staged` removes its files; the command line also
/// removes them on SIGINT, SIGTERM and SIGHUP through [`remove_staging_files`].
#[derive(Debug)]
pub struct Staged {
    dir: std::path::PathBuf,
    staged: Vec<(tempfile::TempPath, std::path::PathBuf)>,
}

/// The staging files of every live [`Staged`] of this process.
static LIVE: std::sync::Mutex<Vec<std::path::PathBuf>> = std::sync::Mutex::new(Vec::new());

fn live() -> std::sync::MutexGuard<'static, Vec<std::path::PathBuf>> {
    LIVE.lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// Removes every staging file this process has not committed yet: what a signal handler
/// calls before the process exits, so an interrupted run leaves no temporary files.
pub fn remove_staging_files() {
    for path in live().drain(..) {
        let _ = std::fs::remove_file(path);
    }
}

/// Creates an empty staging file for `name` in `dir`, exclusively and under an
/// unpredictable name, and registers it for [`remove_staging_files`].
pub fn staging_file(dir: &Path, name: &str) -> std::io::Result<tempfile::TempPath> {
    Ok(staging_open(dir, name)?.into_temp_path())
}

/// [`staging_file`], open for writing: what is written through it cannot go anywhere else,
/// whatever happens to the name meanwhile.
fn staging_open(dir: &Path, name: &str) -> std::io::Result<tempfile::NamedTempFile> {
    let suffix = format!("-{name}");
    let mut builder = tempfile::Builder::new();
    builder.prefix(".direx-").suffix(&suffix).rand_bytes(12);
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        // Outputs get the permissions of any new file (0666 less the umask), not 0600.
        builder.permissions(std::fs::Permissions::from_mode(0o666));
    }
    let temp = builder.tempfile_in(dir)?;
    live().push(temp.path().to_path_buf());
    Ok(temp)
}

/// Takes `path` off the files [`remove_staging_files`] removes (it was moved into place or
/// is about to be removed by its owner).
pub fn forget_staging_file(path: &Path) {
    live().retain(|p| p != path);
}

impl Staged {
    /// Outputs to go into `dir` (created if missing).
    pub fn new(dir: &Path) -> Result<Self, OutputError> {
        std::fs::create_dir_all(dir).map_err(|source| OutputError::CreateDir {
            path: dir.to_owned(),
            source,
        })?;
        if !dir.is_dir() {
            return Err(OutputError::NotADirectory(dir.to_owned()));
        }
        Ok(Self {
            dir: dir.to_owned(),
            staged: Vec::new(),
        })
    }

    /// Staging for the one file `path`, in its directory; returns the temporary path to
    /// write it to.
    pub fn beside(path: &Path) -> Result<(Self, std::path::PathBuf), OutputError> {
        let (dir, name) = split(path)?;
        let mut staged = Self::new(dir)?;
        let temp = staged.path(&name)?;
        Ok((staged, temp))
    }

    /// The temporary path for the output `name`, created empty; write it there, then
    /// [`commit`](Self::commit).
    pub fn path(&mut self, name: &str) -> Result<std::path::PathBuf, OutputError> {
        let final_path = self.dir.join(name);
        let temp = staging_file(&self.dir, name).map_err(|source| OutputError::Write {
            path: final_path.clone(),
            source,
        })?;
        let path = temp.to_path_buf();
        self.staged.push((temp, final_path));
        Ok(path)
    }

    /// Writes `name` through `write` into its temporary file.
    pub fn write(
        &mut self,
        name: &str,
        write: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
    ) -> Result<(), OutputError> {
        let final_path = self.dir.join(name);
        let failed = |source| OutputError::Write {
            path: final_path.clone(),
            source,
        };
        let mut temp = staging_open(&self.dir, name).map_err(failed)?;
        let written = write_to(temp.as_file_mut(), write);
        let temp = temp.into_temp_path();
        if let Err(source) = written {
            forget_staging_file(&temp);
            return Err(failed(source));
        }
        self.staged.push((temp, final_path));
        Ok(())
    }

    /// Moves every staged file into place, after checking that each can be: an output
    /// that is a directory fails before any file was moved.
    pub fn commit(mut self) -> Result<Vec<std::path::PathBuf>, OutputError> {
        for (_, final_path) in &self.staged {
            if let Ok(meta) = std::fs::symlink_metadata(final_path)
                && meta.is_dir()
            {
                return Err(OutputError::Replace {
                    path: final_path.clone(),
                    source: std::io::Error::new(
                        std::io::ErrorKind::IsADirectory,
                        "a directory is in the way",
                    ),
                });
            }
        }
        let staged = std::mem::take(&mut self.staged);
        let mut done = Vec::with_capacity(staged.len());
        for (temp, final_path) in staged {
            let path = temp.to_path_buf();
            temp.persist(&final_path)
                .map_err(|e| OutputError::Replace {
                    path: final_path.clone(),
                    source: e.error,
                })?;
            forget_staging_file(&path);
            done.push(final_path);
        }
        Ok(done)
    }
}

impl Drop for Staged {
    /// Removes temporary files that were never committed (the `TempPath`s delete their
    /// files as they drop).
    fn drop(&mut self) {
        for (temp, _) in &self.staged {
            forget_staging_file(temp);
        }
    }
}

/// The directory of the output `path` (`.` when it has none) and its file name.
fn split(path: &Path) -> Result<(&Path, String), OutputError> {
    let dir = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .ok_or_else(|| OutputError::NotAFileName(path.to_owned()))?;
    Ok((dir, name))
}

/// Writes `file` through a buffer, flushes it and syncs it to disk, reporting any write
/// error.
fn write_to(
    file: &mut std::fs::File,
    write: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
) -> std::io::Result<()> {
    let mut f = std::io::BufWriter::new(&mut *file);
    write(&mut f)?;
    f.flush()?;
    drop(f);
    file.sync_all()
}

/// Writes `path` atomically: into a temporary file beside it, then renamed over it.
pub fn write_atomic(
    path: &Path,
    write: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
) -> Result<(), OutputError> {
    let (dir, name) = split(path)?;
    let mut staged = Staged::new(dir)?;
    staged.write(&name, write)?;
    staged.commit().map(|_| ())
}

#[cfg(test)]
mod number_tests {
    use super::*;

    #[test]
    fn numbers_read_with_header_comments_and_named_errors() {
        let t = parse_numbers_csv("# costs\nt, e1\n0, 0.5\n\n0.1, -1e-3\n", "e.csv").unwrap();
        assert_eq!(t.header, Some(vec!["t".to_owned(), "e1".to_owned()]));
        assert_eq!(t.rows, vec![vec![0.0, 0.5], vec![0.1, -1e-3]]);
        let plain = parse_numbers_csv("1\n2\n3\n", "c.csv").unwrap();
        assert_eq!(plain.header, None);
        assert_eq!(plain.rows.len(), 3);
        let e = parse_numbers_csv("t,e\n0,1\n0.1,x\n", "e.csv").unwrap_err();
        assert_eq!((e.row, e.column.as_deref()), (Some(3), Some("2")), "{e}");
        assert!(e.to_string().contains("not a number: `x`"), "{e}");
        let e = parse_numbers_csv("1,2\n3\n", "e.csv").unwrap_err();
        assert!(e.to_string().contains("row 2: 1 fields, expected 2"), "{e}");
        let e = parse_numbers_csv("1\nNaN\n", "e.csv").unwrap_err();
        assert!(e.to_string().contains("not finite"), "{e}");
        assert!(parse_numbers_csv("# nothing\n", "e.csv").is_err());
    }
}
