//! One parallel call for a whole campaign: FRF estimation per flight, then every (flight, structure) fit and
//! its time-domain fit percent, spread over rayon's pool.

use super::fitting::{FitData, FitOptions, TfFit};
use super::frf::{estimate_frf, Frf, FrfOptions};
use super::output_error::{extend, fit_output_error, reduce, start_cost, OeOptions};
use super::simulate::{
    fit_percents, output_variation, percent_of, residual_lags_of, ResidualLags, SimOptions,
};
use crate::error::{invalid, QuadError, Result};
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
    /// The simulation error's lag products on the item's record (with `FitOptions::residual_lags` > 0), or why
    /// the model cannot be simulated.
    pub residual: Option<Result<ResidualLags>>,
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

/// The successful fits so far (`out`, aligned with `structs`) of the structures (np, nz) contains with one pole
/// fewer or one zero fewer: the warm starts of (np, nz).
fn fitted_neighbours<'a>(
    structs: &[(usize, usize)],
    out: &'a [Option<Result<TfFit>>],
    np: usize,
    nz: usize,
) -> Vec<&'a TfFit> {
    structs
        .iter()
        .zip(out)
        .filter(|((p, z), _)| (*p + 1 == np && *z == nz) || (*p == np && *z + 1 == nz))
        .filter_map(|(_, r)| r.as_ref().and_then(|r| r.as_ref().ok()))
        .collect()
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
        let warm = fitted_neighbours(structs, &out, np, nz);
        out[i] = Some(data.fit(np, nz, fit, &warm));
    }
    out.into_iter()
        .map(|r| r.unwrap_or_else(|| invalid("structure was not fitted")))
        .collect()
}

/// Output-error fits of every structure on `record`, one parallel task per fit, structures in order of
/// increasing size so each starts from the best of its frequency-domain fit and its smaller neighbours'
/// optima extended to it (a larger structure then never ends worse than a nested smaller one). The result
/// depends only on the data, not on the thread count.
fn output_error_fits(
    fd: Vec<Result<TfFit>>,
    structs: &[(usize, usize)],
    record: &Record,
    fit: &FitOptions,
    sim: &SimOptions,
    decimate: usize,
) -> Vec<Result<TfFit>> {
    let opts = OeOptions {
        max_iter: fit.refine_time,
        fit_delay: fit.refine_delay,
        decimate,
        ..OeOptions::default()
    };
    let mut levels: Vec<usize> = structs.iter().map(|(p, z)| p + z).collect();
    levels.sort_unstable();
    levels.dedup();
    let mut out: Vec<Option<Result<TfFit>>> = vec![None; structs.len()];
    for &lv in &levels {
        let idx = at_level(structs, lv);
        let done: Vec<Result<TfFit>> = idx
            .par_iter()
            .with_max_len(1)
            .map(|&i| {
                if fit.cancelled() {
                    return Err(QuadError::Interrupted);
                }
                let (np, nz) = structs[i];
                let nyquist = std::f64::consts::PI / record.dt;
                let neighbours = fitted_neighbours(structs, &out, np, nz);
                let mut starts: Vec<TfFit> = fd[i].as_ref().ok().cloned().into_iter().collect();
                for f in &neighbours {
                    starts.extend(extend(f, np, nz, nyquist, false));
                }
                if starts.is_empty() {
                    return fd[i].clone();
                }
                let fit = fit_output_error(&starts, &record.u, &record.y, record.dt, sim, &opts);
                nested_at_least(fit, &neighbours, np, nz, record, sim, &opts)
            })
            .collect();
        for (i, r) in idx.into_iter().zip(done) {
            out[i] = Some(r);
        }
    }
    if opts.fit_delay {
        downward(&mut out, structs, &levels, record, fit, sim, &opts);
    }
    out.into_iter()
        .map(|r| r.unwrap_or_else(|| invalid("structure was not fitted")))
        .collect()
}

/// Indices of the structures with `lv` poles and zeros in all (one level of the sweeps).
fn at_level(structs: &[(usize, usize)], lv: usize) -> Vec<usize> {
    (0..structs.len())
        .filter(|&i| structs[i].0 + structs[i].1 == lv)
        .collect()
}

/// The second sweep of [`output_error_fits`] with the delay estimated: each structure also starts from the
/// optimum of the one real pole larger, that pole turned into delay ([`reduce`]), and is refitted from it (as
/// the first sweep fits, block means first) when that start is already better on the whole record than its
/// fit (the delay's basins: a slow pole and the delay trade lag, and the coarse stage can rank the basins
/// wrongly). Largest structures first, so an improvement passes down; then the nesting rule again, upward,
/// for the rows above an improved one.
fn downward(
    out: &mut [Option<Result<TfFit>>],
    structs: &[(usize, usize)],
    levels: &[usize],
    record: &Record,
    fit: &FitOptions,
    sim: &SimOptions,
    opts: &OeOptions,
) {
    let whole = OeOptions {
        decimate: 1,
        ..*opts
    };
    for &lv in levels.iter().rev() {
        let idx = at_level(structs, lv);
        let shared: &[Option<Result<TfFit>>] = out;
        let done: Vec<Option<TfFit>> = idx
            .par_iter()
            .with_max_len(1)
            .map(|&i| {
                if fit.cancelled() {
                    return None;
                }
                let (np, nz) = structs[i];
                let cur = shared[i].as_ref()?.as_ref().ok()?;
                let j = structs.iter().position(|&s| s == (np + 1, nz))?;
                let big = shared[j].as_ref()?.as_ref().ok()?;
                let starts = reduce(big, np, nz);
                let (u, y) = (&record.u, &record.y);
                let c = start_cost(&starts, u, y, record.dt, sim, &whole)?;
                // Worth a refit from one residual variance better (a NaN cost never is).
                let better = c < cur.cost * (1.0 - 1.0 / y.len() as f64);
                if !better {
                    return None;
                }
                let mut g = fit_output_error(&starts, u, y, record.dt, sim, opts).ok()?;
                g.lm_iterations += cur.lm_iterations;
                (g.cost < cur.cost).then_some(g)
            })
            .collect();
        for (i, g) in idx.into_iter().zip(done) {
            if let Some(g) = g {
                out[i] = Some(Ok(g));
            }
        }
    }
    for &lv in levels {
        let idx = at_level(structs, lv);
        let shared: &[Option<Result<TfFit>>] = out;
        let done: Vec<Option<Result<TfFit>>> = idx
            .par_iter()
            .with_max_len(1)
            .map(|&i| {
                let (np, nz) = structs[i];
                let cur = shared[i].clone()?;
                let neighbours = fitted_neighbours(structs, shared, np, nz);
                Some(nested_at_least(cur, &neighbours, np, nz, record, sim, opts))
            })
            .collect();
        for (i, r) in idx.into_iter().zip(done) {
            if r.is_some() {
                out[i] = r;
            }
        }
    }
}

/// `fit` of structure (np, nz), or, when it ended worse than one of the smaller structures it contains (the
/// neighbours' optima: a local optimum of another basin, e.g. reached from the coarse stage) by more than
/// [`NEST_SLACK`] residual variances, the fit on the whole record from those optima extended to (np, nz) as
/// nearly exactly as the model admits, whichever is better: a row's cost never exceeds a nested smaller
/// structure's by more than that slack or that extension's sub-sample delay.
fn nested_at_least(
    fit: Result<TfFit>,
    neighbours: &[&TfFit],
    np: usize,
    nz: usize,
    record: &Record,
    sim: &SimOptions,
    opts: &OeOptions,
) -> Result<TfFit> {
    let floor = neighbours
        .iter()
        .map(|f| f.cost)
        .fold(f64::INFINITY, f64::min);
    // Worse by more than NEST_SLACK residual variances: a refit from the nested optimum gains about what the
    // row is above it, so a smaller excess is not worth a whole-record fit.
    let slack = 1.0 + NEST_SLACK / record.y.len().max(1) as f64;
    let worse = match &fit {
        Ok(f) => f.cost > floor * slack || f.cost.is_nan(),
        Err(_) => floor.is_finite(),
    };
    if !worse {
        return fit;
    }
    let nyquist = std::f64::consts::PI / record.dt;
    let starts: Vec<TfFit> = neighbours
        .iter()
        .filter_map(|f| extend(f, np, nz, nyquist, true))
        .collect();
    let whole = OeOptions {
        decimate: 1,
        ..*opts
    };
    match (
        fit,
        fit_output_error(&starts, &record.u, &record.y, record.dt, sim, &whole),
    ) {
        (Ok(f), Ok(mut g)) if g.cost < f.cost => {
            g.lm_iterations += f.lm_iterations;
            Ok(g)
        }
        (Ok(f), _) => Ok(f),
        (Err(_), Ok(g)) => Ok(g),
        (Err(e), Err(_)) => Err(e),
    }
}

/// Residual variances (sse / N) by which a row may end above a smaller structure nested in it before
/// [`nested_at_least`] refits it: below the resolution of the fits' own stopping rules (a variance is what a
/// one-standard-deviation parameter change costs).
const NEST_SLACK: f64 = 0.5;

/// Levenberg-Marquardt cap and tolerance of the frequency-domain fits when they start output-error fits.
const START_LM_ITERATIONS: usize = 30;
const START_TOLERANCE: f64 = 1e-6;

/// Samples per kept sample in the coarse stage of the output-error fits: the kept rate stays at least
/// `COARSE_RATE` times the highest frequency the item's data weigh, so the decimated record still resolves the
/// excited band (the first-order hold's interpolation error there is then about 1 %).
fn coarse_decimation(item: &FitItem, dt: f64) -> usize {
    const COARSE_RATE: f64 = 20.0;
    let top = item
        .omega
        .iter()
        .zip(&item.weights)
        .filter(|(_, w)| **w > 0.0)
        .map(|(o, _)| *o)
        .fold(0.0, f64::max);
    if !(top > 0.0 && dt > 0.0) {
        return 1;
    }
    let d = (2.0 * std::f64::consts::PI / (dt * COARSE_RATE * top)).floor();
    if d.is_finite() && d >= 2.0 {
        d.min(1e6) as usize
    } else {
        1
    }
}

/// Weighted RMS error of a fit relative to the item's data.
fn frf_error(item: &FitItem, f: &TfFit) -> f64 {
    let g = f.response(&item.omega);
    let (mut e2, mut h2) = (0.0, 0.0);
    for ((gk, hk), wk) in g.iter().zip(&item.response).zip(&item.weights) {
        e2 += (wk * (gk - hk).norm()).powi(2);
        h2 += (wk * hk.norm()).powi(2);
    }
    if h2 > 0.0 {
        (e2 / h2).sqrt()
    } else {
        f64::NAN
    }
}

/// Fits every structure to one item, refines them on `record` (the item's, passed apart so callers need not
/// copy it) when asked, and judges them: the fit percents of all its models in one pass over the record
/// (models of equal order side by side).
fn fit_and_judge(
    item: &FitItem,
    record: Option<&Record>,
    index: usize,
    structs: &[(usize, usize)],
    fit: &FitOptions,
    sim: &SimOptions,
) -> Vec<FitRow> {
    if fit.cancelled() {
        return structs
            .iter()
            .map(|&(np, nz)| FitRow {
                item: index,
                n_poles: np,
                n_zeros: nz,
                fit: Err(QuadError::Interrupted),
                fit_percent: None,
                frf_error: f64::NAN,
                residual: None,
            })
            .collect();
    }
    let refine = record.is_some() && fit.refine_time > 0;
    // Frequency-domain fits that only start the output-error ones need not be polished to 1e-9.
    let start_opts = FitOptions {
        lm_iterations: fit.lm_iterations.min(START_LM_ITERATIONS),
        tolerance: fit.tolerance.max(START_TOLERANCE),
        ..fit.clone()
    };
    let mut fits = fit_item(item, structs, if refine { &start_opts } else { fit });
    if let (Some(r), true) = (record, refine) {
        fits = output_error_fits(fits, structs, r, fit, sim, coarse_decimation(item, r.dt));
    }
    let mut fps: Vec<Option<Result<f64>>> = vec![None; fits.len()];
    // With the lag products asked for, each row's simulation error is computed once (one parallel task per
    // row) and its fit percent is its lag-0 sum; else the fit percents of all rows in one pass.
    let keep_lags = record.is_some() && fit.residual_lags > 0;
    let residuals: Vec<Option<Result<ResidualLags>>> = fits
        .par_iter()
        .with_max_len(1)
        .map(|res| {
            let (r, f) = (record?, res.as_ref().ok()?);
            keep_lags.then(|| {
                residual_lags_of(
                    &f.num,
                    &f.den,
                    f.delay,
                    &r.u,
                    &r.y,
                    r.dt,
                    sim,
                    fit.residual_lags,
                )
            })
        })
        .collect();
    if let Some(r) = record {
        let ok: Vec<usize> = (0..fits.len()).filter(|&k| fits[k].is_ok()).collect();
        if keep_lags {
            let variation = output_variation(&r.y);
            for &k in &ok {
                fps[k] = Some(match (&variation, &residuals[k]) {
                    (Ok(v), Some(Ok(l))) => percent_of(l.sums[0], *v),
                    (Err(e), _) | (_, Some(Err(e))) => Err(e.clone()),
                    (_, None) => invalid("model was not simulated"),
                });
            }
        } else {
            let models: Vec<(&[f64], &[f64], f64)> = ok
                .iter()
                .filter_map(|&k| fits[k].as_ref().ok())
                .map(|f| (f.num.as_slice(), f.den.as_slice(), f.delay))
                .collect();
            for (&k, v) in ok.iter().zip(fit_percents(&models, &r.u, &r.y, r.dt, sim)) {
                fps[k] = Some(v);
            }
        }
    }
    fits.into_iter()
        .zip(fps)
        .zip(residuals)
        .zip(structs)
        .map(|(((res, fp), resid), &(np, nz))| {
            let frf_error = res.as_ref().map(|f| frf_error(item, f)).unwrap_or(f64::NAN);
            FitRow {
                item: index,
                n_poles: np,
                n_zeros: nz,
                fit: res,
                fit_percent: fp,
                frf_error,
                residual: resid,
            }
        })
        .collect()
}

/// Runs `job` on every index in parallel, largest `size` first (so no long job starts last), and returns the
/// results in index order.
fn largest_first<T: Send>(sizes: &[usize], job: impl Fn(usize) -> T + Sync + Send) -> Vec<T> {
    let mut order: Vec<usize> = (0..sizes.len()).collect();
    order.sort_by_key(|&i| std::cmp::Reverse(sizes[i]));
    let mut done: Vec<(usize, T)> = order
        .into_par_iter()
        .with_max_len(1)
        .map(|i| (i, job(i)))
        .collect();
    done.sort_by_key(|(i, _)| *i);
    done.into_iter().map(|(_, t)| t).collect()
}

/// Fits every structure to every item (items in parallel, largest first; structures of one item
/// warm-starting each other), then judges every fit (fit percent, FRF error); rows come back ordered by
/// item, then structure.
pub fn fit_batch(
    items: &[FitItem],
    structs: &[(usize, usize)],
    fit: &FitOptions,
    sim: &SimOptions,
) -> Vec<FitRow> {
    let sizes: Vec<usize> = items
        .iter()
        .map(|it| it.omega.len() + it.record.as_ref().map(|r| r.u.len() / 64).unwrap_or(0))
        .collect();
    largest_first(&sizes, |i| {
        fit_and_judge(&items[i], items[i].record.as_ref(), i, structs, fit, sim)
    })
    .into_iter()
    .flatten()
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
    // One task per record: its FRF, then its fits and their judgement (largest records first).
    let sizes: Vec<usize> = records.iter().map(|r| r.u.len()).collect();
    let done: Vec<Result<(Frf, Vec<FitRow>)>> = largest_first(&sizes, |i| {
        let r = &records[i];
        let f = estimate_frf(&r.u, &r.y, r.dt, &frf_opts[i])?;
        let item = FitItem::from_frf(&f, None, delays[i]);
        let rows = fit_and_judge(&item, Some(r), i, structs, fit, sim);
        Ok((f, rows))
    });
    if fit.cancelled() {
        return Err(QuadError::Interrupted);
    }
    let mut frfs = Vec::with_capacity(done.len());
    let mut rows = Vec::with_capacity(done.len() * structs.len());
    for (i, d) in done.into_iter().enumerate() {
        match d {
            Ok((f, r)) => {
                frfs.push(f);
                rows.extend(r);
            }
            Err(e) => return invalid(format!("data item {i}: {e}")),
        }
    }
    Ok((frfs, rows))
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
