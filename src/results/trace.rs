//! A run's trace as CSV: one row per kept sample, written by `mc-study sim --trace` and
//! for the worst runs of a study, read back by the report to draw them.

use std::path::Path;

use crate::model::TraceRow;

/// The trace's columns.
pub const TRACE_COLUMNS: [&str; 19] = [
    "t", "q_1", "q_2", "q_ref_1", "q_ref_2", "y_hat0_1", "y_hat0_2", "rho0_1", "rho0_2", "v_1",
    "v_2", "u_1", "u_2", "ud_1", "ud_2", "x", "y", "x_ref", "y_ref",
];

fn values(r: &TraceRow) -> [f64; 19] {
    [
        r.t,
        r.q[0],
        r.q[1],
        r.q_ref[0],
        r.q_ref[1],
        r.y_hat0[0],
        r.y_hat0[1],
        r.rho0[0],
        r.rho0[1],
        r.v[0],
        r.v[1],
        r.u[0],
        r.u[1],
        r.ud[0],
        r.ud[1],
        r.p[0],
        r.p[1],
        r.p_ref[0],
        r.p_ref[1],
    ]
}

/// The trace as CSV bytes.
pub fn to_csv(rows: &[TraceRow]) -> Result<Vec<u8>, csv::Error> {
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record(TRACE_COLUMNS)?;
    for r in rows {
        w.write_record(values(r).iter().map(|x| x.to_string()))?;
    }
    w.into_inner().map_err(|e| e.into_error().into())
}

/// Writes the trace to `path`, through a temporary file and a rename (so a file of that
/// name is replaced, never written through: a hard link to it keeps its content).
pub fn write(path: &Path, rows: &[TraceRow]) -> std::io::Result<()> {
    let bytes = to_csv(rows).map_err(std::io::Error::other)?;
    let tmp = path.with_file_name(format!(
        ".{}.tmp-{}",
        path.file_name()
            .map_or("trace".into(), |n| n.to_string_lossy()),
        std::process::id()
    ));
    let written = std::fs::write(&tmp, bytes).and_then(|_| std::fs::rename(&tmp, path));
    if written.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    written
}

/// Reads a trace written by [`write`]; an error names the line.
pub fn read(path: &Path) -> Result<Vec<TraceRow>, String> {
    let bad = |line: usize, e: &dyn std::fmt::Display| format!("{}:{line}: {e}", path.display());
    let f = super::folder::open_regular(path).map_err(|e| bad(1, &e))?;
    // A trace holds a few hundred rows (at most one per sample of a run).
    if f.metadata().map_err(|e| bad(1, &e))?.len() > 1 << 30 {
        return Err(bad(1, &"more than 1 GiB: not a trace mc-study wrote"));
    }
    let mut rd = csv::Reader::from_reader(std::io::BufReader::new(f));
    let head: Vec<String> = rd
        .headers()
        .map_err(|e| bad(1, &e))?
        .iter()
        .map(String::from)
        .collect();
    if head != TRACE_COLUMNS {
        return Err(bad(1, &"not a trace: unexpected columns"));
    }
    let mut rows = Vec::new();
    for (i, rec) in rd.records().enumerate() {
        let rec = rec.map_err(|e| bad(i + 2, &e))?;
        let f: Vec<f64> = rec
            .iter()
            .map(|x| x.parse::<f64>())
            .collect::<Result<_, _>>()
            .map_err(|e| bad(i + 2, &e))?;
        if f.len() != TRACE_COLUMNS.len() {
            return Err(bad(i + 2, &"wrong number of values"));
        }
        rows.push(TraceRow {
            t: f[0],
            q: [f[1], f[2]],
            q_ref: [f[3], f[4]],
            y_hat0: [f[5], f[6]],
            rho0: [f[7], f[8]],
            v: [f[9], f[10]],
            u: [f[11], f[12]],
            ud: [f[13], f[14]],
            p: [f[15], f[16]],
            p_ref: [f[17], f[18]],
        });
    }
    Ok(rows)
}
