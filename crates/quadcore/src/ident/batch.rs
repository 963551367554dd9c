//! One parallel call for a whole campaign: FRF estimation per flight, then every (flight, structure) fit and
//! its time-domain fit percent, spread over rayon's pool.

use super::fitting::{FitData, FitOptions, TfFit};
use super::frf::{estimate_frf, Frf, FrfOptions};
use super::output_error::refine_output_error;
use super::simulate::{fit_percent, SimOptions};
use crate::error::{invalid, Result};
use nalgebra::Complex;
use rayon::prelude::*;

type C = Complex<f64>;

/// A sampled record: reference `u` -> output `y`, sample time `dt` (s).
#[derive(Debug, Clone)]
pub struct Record {
    pub u: Vec<f64>,
    pub y: Vec<f64>,
    pub dt: f64,
}

/// Frequency data to fit, with the record to judge the fit on when there is one.
#[derive(Debug, Clone)]
pub struct FitItem {
    pub omega: Vec<f64>,
    pub response: Vec<C>,
    pub weights: Vec<f64>,
    pub record: Option<Record>,
    /// Delay (s) modelled for this item.
    pub delay: f64,
}

impl FitItem {
    /// An item from an estimated FRF with its coherence weights.
    pub fn from_frf(frf: &Frf, record: Option<Record>, delay: f64) -> Self {
        FitItem {
            omega: frf.omega.clone(),
            response: frf.response.clone(),
            weights: frf.fit_weights(),
            record,
            delay,
        }
    }
}

/// The outcome of one (item, structure) fit.
#[derive(Debug, Clone)]
pub struct FitRow {
    pub item: usize,
    pub n_poles: usize,
    pub n_zeros: usize,
    /// The fit, or why it failed.
    pub fit: Result<TfFit>,
    /// Time-domain fit percent on the item's record (None without a record).
    pub fit_percent: Option<Result<f64>>,
    /// Weighted RMS error relative to the data, sqrt(sum w^2 |G - H|^2 / sum w^2 |H|^2) (NaN when the fit failed).
    pub frf_error: f64,
}

/// Every structure (n_poles, n_zeros) with n_zeros <= n_poles from the given ranges.
pub fn structures(poles: &[usize], zeros: &[usize]) -> Vec<(usize, usize)> {
    let mut v = Vec::new();
    for &p in poles {
        for &z in zeros {
            if z <= p {
                v.push((p, z));
            }
        }
    }
    v
}

/// Fits the structures of one item in order of increasing size, each warm-started from its neighbours with
/// one pole fewer and one zero fewer.
fn fit_item(item: &FitItem, structs: &[(usize, usize)], fit: &FitOptions) -> Vec<Result<TfFit>> {
    let mut data = match FitData::new(&item.omega, &item.response, &item.weights, item.delay) {
        Ok(d) => d,
        Err(e) => return vec![Err(e); structs.len()],
    };
    let mut order: Vec<usize> = (0..structs.len()).collect();
    order.sort_by_key(|&i| (structs[i].0 + structs[i].1, structs[i].0));
    let mut out: Vec<Option<Result<TfFit>>> = vec![None; structs.len()];
    for &i in &order {
        let (np, nz) = structs[i];
        let warm: Vec<&TfFit> = structs
            .iter()
            .zip(&out)
            .filter(|((p, z), _)| (*p + 1 == np && *z == nz) || (*p == np && *z + 1 == nz))
            .filter_map(|(_, r)| r.as_ref().and_then(|r| r.as_ref().ok()))
            .collect();
        out[i] = Some(data.fit(np, nz, fit, &warm));
    }
    out.into_iter()
        .map(|r| r.unwrap_or_else(|| invalid("structure was not fitted")))
        .collect()
}

fn judge(
    item: &FitItem,
    index: usize,
    (np, nz): (usize, usize),
    res: Result<TfFit>,
    fit: &FitOptions,
    sim: &SimOptions,
) -> FitRow {
    let res = match (res, &item.record) {
        (Ok(f), Some(r)) if fit.refine_time > 0 => {
            refine_output_error(&f, &r.u, &r.y, r.dt, sim, fit.refine_time, fit.refine_delay)
        }
        (res, _) => res,
    };
    let (fp, frf_error) = match &res {
        Ok(f) => {
            let fp = item
                .record
                .as_ref()
                .map(|r| fit_percent(&f.num, &f.den, f.delay, &r.u, &r.y, r.dt, sim));
            let g = f.response(&item.omega);
            let (mut e2, mut h2) = (0.0, 0.0);
            for ((gk, hk), wk) in g.iter().zip(&item.response).zip(&item.weights) {
                e2 += (wk * (gk - hk).norm()).powi(2);
                h2 += (wk * hk.norm()).powi(2);
            }
            (fp, if h2 > 0.0 { (e2 / h2).sqrt() } else { f64::NAN })
        }
        Err(_) => (None, f64::NAN),
    };
    FitRow {
        item: index,
        n_poles: np,
        n_zeros: nz,
        fit: res,
        fit_percent: fp,
        frf_error,
    }
}

/// Fits every structure to every item (items in parallel, structures of one item warm-starting each other),
/// then judges every fit (fit percent, FRF error) in parallel; rows come back ordered by item, then structure.
pub fn fit_batch(
    items: &[FitItem],
    structs: &[(usize, usize)],
    fit: &FitOptions,
    sim: &SimOptions,
) -> Vec<FitRow> {
    let fits: Vec<Vec<Result<TfFit>>> = items
        .par_iter()
        .map(|it| fit_item(it, structs, fit))
        .collect();
    let jobs: Vec<(usize, usize, Result<TfFit>)> = fits
        .into_iter()
        .enumerate()
        .flat_map(|(i, v)| v.into_iter().enumerate().map(move |(j, r)| (i, j, r)))
        .collect();
    jobs.into_par_iter()
        .map(|(i, j, r)| judge(&items[i], i, structs[j], r, fit, sim))
        .collect()
}

/// The whole identification of a campaign: FRF per record (options and delay per record), then [`fit_batch`].
/// An FRF that cannot be estimated fails the whole call with a message naming the record.
pub fn identify(
    records: &[Record],
    frf_opts: &[FrfOptions],
    delays: &[f64],
    structs: &[(usize, usize)],
    fit: &FitOptions,
    sim: &SimOptions,
) -> Result<(Vec<Frf>, Vec<FitRow>)> {
    if frf_opts.len() != records.len() || delays.len() != records.len() {
        return invalid("one FRF option set and one delay per record are needed");
    }
    let frfs: Vec<Result<Frf>> = records
        .par_iter()
        .zip(frf_opts.par_iter())
        .map(|(r, o)| estimate_frf(&r.u, &r.y, r.dt, o))
        .collect();
    let mut out = Vec::with_capacity(frfs.len());
    for (i, f) in frfs.into_iter().enumerate() {
        match f {
            Ok(f) => out.push(f),
            Err(e) => return invalid(format!("data item {i}: {e}")),
        }
    }
    let items: Vec<FitItem> = out
        .iter()
        .zip(records)
        .zip(delays)
        .map(|((f, r), &d)| FitItem::from_frf(f, Some(r.clone()), d))
        .collect();
    let rows = fit_batch(&items, structs, fit, sim);
    Ok((out, rows))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ident::simulate::{simulate_tf, Hold};
    use std::f64::consts::PI;

    #[test]
    fn campaign_of_two_flights_finds_the_true_structure_best() {
        let dt = 0.002;
        let period = 20000;
        let k = (100.0f64).ln() / 40.0;
        let u: Vec<f64> = (0..3 * period)
            .map(|i| {
                let t = (i % period) as f64 * dt;
                0.1 * (2.0 * PI * 0.05 * ((k * t).exp() - 1.0) / k).sin()
            })
            .collect();
        let num = [1547.4];
        let den = [1.0, 15.493, 444.7756, 2097.6192];
        let y = simulate_tf(&num, &den, 0.0, &u, dt, Hold::Foh).unwrap();
        let rec = Record { u, y, dt };
        let records = vec![rec.clone(), rec];
        let s = structures(&[2, 3, 4], &[0, 1]);
        let (frfs, rows) = identify(
            &records,
            &[FrfOptions::default(), FrfOptions::default()],
            &[0.0, 0.0],
            &s,
            &FitOptions::default(),
            &SimOptions::default(),
        )
        .unwrap();
        assert_eq!(frfs.len(), 2);
        assert_eq!(rows.len(), 2 * s.len());
        let r3 = rows
            .iter()
            .find(|r| r.n_poles == 3 && r.n_zeros == 0)
            .unwrap();
        let fp = *r3.fit_percent.as_ref().unwrap().as_ref().unwrap();
        assert!(fp > 99.0, "{fp}");
        let r2 = rows
            .iter()
            .find(|r| r.n_poles == 2 && r.n_zeros == 0)
            .unwrap();
        assert!(*r2.fit_percent.as_ref().unwrap().as_ref().unwrap() < fp);
    }
}
