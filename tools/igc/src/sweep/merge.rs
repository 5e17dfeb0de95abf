//! `igc sweep merge DIR... --out DIR`: the N shards of one sweep (each a complete
//! `--shard K/N` run) joined into the files one run writes: `flights.csv` byte for byte, in
//! flight order.

use super::flight::header;
use super::record::{finish, read_json, run_record, write_json};
use super::shard::Shard;
use super::spec::Sweep;
use serde_json::json;
use std::path::{Path, PathBuf};

/// A shard's directory and what its `sweep.json` says.
struct Part {
    dir: PathBuf,
    shard: Shard,
    wall_s: f64,
}

/// Checks that `dirs` hold every shard of one sweep, each complete; returns the sweep.
fn check_parts(dirs: &[PathBuf]) -> Result<(Sweep, Vec<Part>), String> {
    let mut first: Option<(serde_json::Value, PathBuf)> = None;
    let mut parts = Vec::new();
    for dir in dirs {
        let path = dir.join("sweep.json");
        let rec = read_json(&path)?;
        let n = |k: &str| rec["shard"][k].as_u64();
        let (Some(k), Some(n)) = (n("k"), n("n")) else {
            return Err(format!(
                "{}: no `shard`: not a sweep's record",
                path.display()
            ));
        };
        if rec["complete"] != json!(true) {
            return Err(format!(
                "{}: shard {k}/{n} is not complete: finish it with `igc sweep ... --shard {k}/{n} \
                 --resume --out {}`",
                path.display(),
                dir.display()
            ));
        }
        if let Some((f, fpath)) = &first {
            for key in ["sweep_toml", "scenario_toml", "seed"] {
                if rec[key] != f[key] {
                    return Err(format!(
                        "{}: `{key}` differs from {}'s: not shards of one sweep",
                        path.display(),
                        fpath.display()
                    ));
                }
            }
        } else {
            first = Some((rec.clone(), path.clone()));
        }
        parts.push(Part {
            dir: dir.clone(),
            shard: Shard { k, n },
            wall_s: rec["wall_time_s"].as_f64().unwrap_or(0.0),
        });
    }
    let (rec, _) = first.ok_or("igc sweep merge: give the shards' directories")?;
    let n = parts[0].shard.n;
    let mut ks: Vec<u64> = parts.iter().map(|p| p.shard.k).collect();
    ks.sort_unstable();
    if parts.iter().any(|p| p.shard.n != n) || ks != (1..=n).collect::<Vec<_>>() {
        let have: Vec<String> = parts
            .iter()
            .map(|p| format!("{}/{}", p.shard.k, p.shard.n))
            .collect();
        return Err(format!(
            "igc sweep merge: needs shards 1/{n} to {n}/{n}, once each; got {}",
            have.join(", ")
        ));
    }
    let text = |k: &str| rec[k].as_str().unwrap_or_default().to_string();
    let file = PathBuf::from(text("sweep_file"));
    let sweep = Sweep::from_texts(&file, &text("sweep_toml"), &text("scenario_toml"))?;
    Ok((sweep, parts))
}

/// Joins the shards in `dirs` into `out`.
pub fn merge(
    dirs: &[PathBuf],
    out: &Path,
    worst: usize,
    plots: bool,
    say: bool,
) -> Result<(), String> {
    let (sweep, parts) = check_parts(dirs)?;
    if parts.iter().any(|p| p.dir == out) {
        return Err(format!("--out {}: is one of the shards", out.display()));
    }
    std::fs::create_dir_all(out).map_err(|e| format!("--out {}: {e}", out.display()))?;
    let columns = header(&sweep);
    let mut readers = Vec::new();
    for p in &parts {
        let path = p.dir.join("flights.csv");
        let mut r =
            csv::Reader::from_path(&path).map_err(|e| format!("{}: {e}", path.display()))?;
        let h: Vec<String> = r
            .headers()
            .map_err(|e| format!("{}: {e}", path.display()))?
            .iter()
            .map(String::from)
            .collect();
        if h != columns {
            return Err(format!(
                "{}: its columns are not the sweep's",
                path.display()
            ));
        }
        readers.push((path, r.into_records()));
    }
    let out_csv = out.join("flights.csv");
    let name = out_csv.display().to_string();
    let file = std::fs::File::create(&out_csv).map_err(|e| format!("{name}: {e}"))?;
    let mut w = csv::Writer::from_writer(std::io::BufWriter::new(file));
    w.write_record(&columns)
        .map_err(|e| format!("{name}: {e}"))?;
    // Flight i is in shard i % N + 1, as its (i / N)-th row.
    let n = parts[0].shard.n;
    let by_k: Vec<usize> = (1..=n)
        .map(|k| parts.iter().position(|p| p.shard.k == k).unwrap_or(0))
        .collect();
    for i in 0..sweep.flights {
        let (path, records) = &mut readers[by_k[(i % n) as usize]];
        let rec = records
            .next()
            .ok_or_else(|| format!("{}: ends before flight {i}", path.display()))?
            .map_err(|e| format!("{}: {e}", path.display()))?;
        if rec.get(0) != Some(i.to_string().as_str()) {
            return Err(format!(
                "{}: flight {:?} where flight {i} was due",
                path.display(),
                rec.get(0).unwrap_or("")
            ));
        }
        w.write_record(&rec).map_err(|e| format!("{name}: {e}"))?;
    }
    for (path, records) in &mut readers {
        if records.next().is_some() {
            return Err(format!(
                "{}: rows past the sweep's last flight",
                path.display()
            ));
        }
    }
    w.flush().map_err(|e| format!("{name}: {e}"))?;
    drop(w);
    let mut record = run_record(&sweep, Shard::WHOLE, 0);
    record["threads"] = json!(null);
    record["merged_from"] = json!(parts.iter().map(|p| &p.dir).collect::<Vec<_>>());
    // The shards' summed wall time: what the flights cost, wherever they flew.
    record["wall_time_s"] = json!(parts.iter().map(|p| p.wall_s).sum::<f64>());
    finish(&sweep, out, worst, plots, &mut record, say)?;
    record["complete"] = json!(true);
    write_json(&out.join("sweep.json"), &record)
}
