//! The paper's tables from missions.jsonl: energy per km by regime and method, overhead
//! against ground truth, saving against agnostic and the share of the ground-truth saving
//! recovered, flight statistics, and failures (DESIGN.md §8).

use super::missions::Regime;
use super::run::{Method, Row};
use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write;

/// Mean and sample standard deviation.
fn mean_std(v: &[f64]) -> (f64, f64) {
    if v.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    let var = if v.len() > 1 {
        v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0)
    } else {
        0.0
    };
    (m, var.sqrt())
}

/// One table cell's statistics.
#[derive(Debug, Clone, Copy)]
pub struct Stat {
    pub n: usize,
    pub wh_per_km: (f64, f64),
    pub altitude: f64,
    pub ground_speed: f64,
    pub drag: f64,
    /// How well the planning energy predicted the energy flown in the CFD, over the missions:
    /// (mean, mean absolute, largest absolute) of (planning − CFD) / CFD, percent.
    pub estimate_pct: (f64, f64, f64),
}

/// Everything the report shows.
#[derive(Debug, Clone)]
pub struct Summary {
    pub methods: Vec<Method>,
    pub missions: usize,
    /// Missions every method solved, the ones compared.
    pub common: usize,
    pub failures: BTreeMap<Method, usize>,
    /// (regime or None for all, method) → statistics over the common missions.
    pub stats: BTreeMap<(Option<Regime>, Method), Stat>,
    pub regime_counts: BTreeMap<Option<Regime>, usize>,
    /// Ours' corridor predictions made at mission time (`predict_s` of its rows, every
    /// mission): mean and largest wall seconds, and how many.
    pub ours_predict_s: Option<(f64, f64, usize)>,
}

pub fn summarize(rows: &[Row], methods: &[Method]) -> Summary {
    let mut by_mission: BTreeMap<usize, BTreeMap<Method, &Row>> = BTreeMap::new();
    for r in rows {
        by_mission.entry(r.mission).or_default().insert(r.method, r);
    }
    let mut failures = BTreeMap::new();
    for &m in methods {
        let f = by_mission
            .values()
            .filter(|ms| ms.get(&m).is_none_or(|r| !r.feasible))
            .count();
        failures.insert(m, f);
    }
    let common: BTreeSet<usize> = by_mission
        .iter()
        .filter(|(_, ms)| {
            methods.iter().all(|m| {
                ms.get(m)
                    .is_some_and(|r| r.feasible && r.cfd_wh_per_km.is_some())
            })
        })
        .map(|(&i, _)| i)
        .collect();
    let mut stats = BTreeMap::new();
    let mut regime_counts = BTreeMap::new();
    for regime in [
        None,
        Some(Regime::Tail),
        Some(Regime::Head),
        Some(Regime::Cross),
    ] {
        let ids: Vec<usize> = common
            .iter()
            .copied()
            .filter(|i| regime.is_none_or(|g| by_mission[i].values().next().unwrap().regime == g))
            .collect();
        regime_counts.insert(regime, ids.len());
        for &m in methods {
            let rs: Vec<&Row> = ids.iter().map(|i| by_mission[i][&m]).collect();
            let col = |f: fn(&Row) -> Option<f64>| -> Vec<f64> {
                rs.iter().filter_map(|r| f(r)).collect()
            };
            let avg = |v: Vec<f64>| mean_std(&v).0;
            stats.insert(
                (regime, m),
                Stat {
                    n: rs.len(),
                    wh_per_km: mean_std(&col(|r| r.cfd_wh_per_km)),
                    altitude: avg(col(|r| r.mean_altitude_m)),
                    ground_speed: avg(col(|r| r.mean_ground_speed_ms)),
                    drag: avg(col(|r| r.mean_drag_n)),
                    estimate_pct: estimate_errors(&rs),
                },
            );
        }
    }
    let predict_s: Vec<f64> = rows
        .iter()
        .filter(|r| r.method == Method::Ours)
        .filter_map(|r| r.predict_s)
        .collect();
    let ours_predict_s = (!predict_s.is_empty()).then(|| {
        let max = predict_s.iter().copied().fold(0.0, f64::max);
        (mean_std(&predict_s).0, max, predict_s.len())
    });
    Summary {
        ours_predict_s,
        methods: methods.to_vec(),
        missions: by_mission.len(),
        common: common.len(),
        failures,
        stats,
        regime_counts,
    }
}

/// (mean, mean absolute, largest absolute) relative error of the planning energy against the
/// CFD energy, percent; NaN without rows.
fn estimate_errors(rs: &[&Row]) -> (f64, f64, f64) {
    let rel: Vec<f64> = rs
        .iter()
        .filter_map(|r| match (r.planning_energy_wh, r.cfd_energy_wh) {
            (Some(p), Some(c)) if c > 0.0 => Some(100.0 * (p - c) / c),
            _ => None,
        })
        .collect();
    if rel.is_empty() {
        return (f64::NAN, f64::NAN, f64::NAN);
    }
    let n = rel.len() as f64;
    (
        rel.iter().sum::<f64>() / n,
        rel.iter().map(|e| e.abs()).sum::<f64>() / n,
        rel.iter().fold(0.0f64, |a, e| a.max(e.abs())),
    )
}

fn regime_name(r: Option<Regime>) -> &'static str {
    r.map_or("all", Regime::name)
}

const REGIMES: [Option<Regime>; 4] = [
    Some(Regime::Tail),
    Some(Regime::Head),
    Some(Regime::Cross),
    None,
];

impl Summary {
    fn mean(&self, r: Option<Regime>, m: Method) -> Option<f64> {
        self.stats
            .get(&(r, m))
            .map(|s| s.wh_per_km.0)
            .filter(|v| v.is_finite())
    }

    /// (overhead vs gt %, saving vs agnostic %, share of the gt saving) of method m.
    pub fn ratios(&self, r: Option<Regime>, m: Method) -> (Option<f64>, Option<f64>, Option<f64>) {
        let e = self.mean(r, m);
        let gt = self.mean(r, Method::Gt);
        let agn = self.mean(r, Method::Agnostic);
        let overhead = e.zip(gt).map(|(e, g)| 100.0 * (e - g) / g);
        let saving = e.zip(agn).map(|(e, a)| 100.0 * (a - e) / a);
        let s_gt = gt.zip(agn).map(|(g, a)| (a - g) / a);
        let share = saving
            .zip(s_gt)
            .and_then(|(s, g)| (g.abs() > 1e-12).then(|| s / 100.0 / g));
        (overhead, saving, share)
    }

    pub fn markdown(&self, title: &str) -> String {
        let f = |v: Option<f64>, d: usize| v.map_or("–".to_string(), |v| format!("{v:.d$}"));
        let mut s = String::new();
        let _ = writeln!(s, "# {title}\n");
        let _ = writeln!(
            s,
            "{} missions; {} solved by every method ({}), compared below. Energy is the CFD \
             energy of each planned trajectory, per km of the straight start–goal distance.\n",
            self.missions,
            self.common,
            self.methods
                .iter()
                .map(|m| m.name())
                .collect::<Vec<_>>()
                .join(", ")
        );
        if let Some((mean, max, n)) = self.ours_predict_s {
            let _ = writeln!(
                s,
                "Ours planned in each mission's corridor prediction, made at mission time: \
                 {mean:.2} s on average, {max:.2} s at most ({n} missions, one thread per \
                 worker).\n"
            );
        }
        let _ = writeln!(s, "## Energy per km (Wh/km, mean ± std) by regime\n");
        let mut head = "| regime | missions |".to_string();
        let mut rule = "|---|---:|".to_string();
        for m in &self.methods {
            let _ = write!(head, " {} |", m.name());
            rule.push_str("---:|");
        }
        let _ = writeln!(s, "{head}\n{rule}");
        for r in REGIMES {
            let _ = write!(s, "| {} | {} |", regime_name(r), self.regime_counts[&r]);
            for &m in &self.methods {
                let st = &self.stats[&(r, m)];
                let _ = write!(s, " {:.2} ± {:.2} |", st.wh_per_km.0, st.wh_per_km.1);
            }
            let _ = writeln!(s);
        }
        let _ = writeln!(
            s,
            "\n## Overhead vs ground truth, saving vs agnostic, share of the ground-truth saving\n"
        );
        let _ = writeln!(
            s,
            "| regime | method | overhead vs gt (%) | saving vs agnostic (%) | share of gt saving |\n|---|---|---:|---:|---:|"
        );
        for r in REGIMES {
            for &m in &self.methods {
                let (o, sv, sh) = self.ratios(r, m);
                let _ = writeln!(
                    s,
                    "| {} | {} | {} | {} | {} |",
                    regime_name(r),
                    m.name(),
                    f(o, 2),
                    f(sv, 2),
                    f(sh, 3)
                );
            }
        }
        let _ = writeln!(
            s,
            "\n## Flight statistics (means over the compared missions)\n"
        );
        let _ = writeln!(
            s,
            "| regime | method | altitude (m) | ground speed (m/s) | drag (N) |\n|---|---|---:|---:|---:|"
        );
        for r in REGIMES {
            for &m in &self.methods {
                let st = &self.stats[&(r, m)];
                let _ = writeln!(
                    s,
                    "| {} | {} | {:.1} | {:.2} | {:.3} |",
                    regime_name(r),
                    m.name(),
                    st.altitude,
                    st.ground_speed,
                    st.drag
                );
            }
        }
        let _ = writeln!(
            s,
            "\n## Energy estimate: planned against flown (planning energy vs CFD energy)\n"
        );
        let _ = writeln!(
            s,
            "What a method's plan promised against what the trajectory used in the CFD wind, \
             (planning − CFD) / CFD over the compared missions: a battery reserve has to \
             cover the spread.\n"
        );
        let _ = writeln!(
            s,
            "| regime | method | mean (%) | mean abs. (%) | largest abs. (%) |\n|---|---|---:|---:|---:|"
        );
        for r in REGIMES {
            for &m in &self.methods {
                let (b, mae, max) = self.stats[&(r, m)].estimate_pct;
                // A mean that rounds to zero prints as +0.0, not −0.0.
                let b = if b.abs() < 0.05 { 0.0 } else { b };
                let _ = writeln!(
                    s,
                    "| {} | {} | {b:+.1} | {mae:.1} | {max:.1} |",
                    regime_name(r),
                    m.name()
                );
            }
        }
        let _ = writeln!(
            s,
            "\n## Failures (no feasible trajectory from any warm start)\n"
        );
        let _ = writeln!(s, "| method | failed missions | of |\n|---|---:|---:|");
        for m in &self.methods {
            let _ = writeln!(
                s,
                "| {} | {} | {} |",
                m.name(),
                self.failures[m],
                self.missions
            );
        }
        s
    }

    pub fn csv(&self) -> String {
        let mut s = String::from(
            "regime,method,missions,wh_per_km_mean,wh_per_km_std,overhead_vs_gt_pct,saving_vs_agnostic_pct,share_of_gt_saving,mean_altitude_m,mean_ground_speed_ms,mean_drag_n,failures,estimate_mean_pct,estimate_mean_abs_pct,estimate_max_abs_pct\n",
        );
        let f = |v: Option<f64>| v.map_or(String::new(), |v| format!("{v:.6}"));
        for r in REGIMES {
            for &m in &self.methods {
                let st = &self.stats[&(r, m)];
                let (o, sv, sh) = self.ratios(r, m);
                let _ = writeln!(
                    s,
                    "{},{},{},{:.6},{:.6},{},{},{},{:.4},{:.4},{:.5},{},{:.4},{:.4},{:.4}",
                    regime_name(r),
                    m.name(),
                    st.n,
                    st.wh_per_km.0,
                    st.wh_per_km.1,
                    f(o),
                    f(sv),
                    f(sh),
                    st.altitude,
                    st.ground_speed,
                    st.drag,
                    self.failures[&m],
                    st.estimate_pct.0,
                    st.estimate_pct.1,
                    st.estimate_pct.2
                );
            }
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(mission: usize, method: Method, regime: Regime, whkm: Option<f64>) -> Row {
        Row {
            mission,
            method,
            psi_deg: 0.0,
            regime,
            start: [0.0; 3],
            goal: [1000.0, 0.0, 0.0],
            distance_m: 1000.0,
            corridor: None,
            feasible: whkm.is_some(),
            solver_status: None,
            iterations: None,
            inits_feasible: 1,
            inits: 1,
            planning_energy_wh: whkm,
            cfd_energy_wh: whkm,
            planning_wh_per_km: whkm,
            cfd_wh_per_km: whkm,
            length_m: Some(1000.0),
            duration_s: Some(100.0),
            mean_altitude_m: Some(75.0),
            mean_ground_speed_ms: Some(10.0),
            mean_airspeed_ms: Some(10.0),
            mean_drag_n: Some(1.0),
            min_clearance_m: None,
            failure: None,
            plan_s: 0.0,
            predict_s: None,
        }
    }

    #[test]
    fn tables_use_common_missions_and_hand_computed_ratios() {
        use Method::*;
        let methods = [Gt, Profile, Agnostic];
        let mut rows = Vec::new();
        // Mission 0 (tail): gt 8, profile 9, agnostic 10. Mission 1 (head): gt 12, profile
        // 14, agnostic 16. Mission 2: profile failed, so it is not compared.
        for (m, reg, e) in [
            (0, Regime::Tail, [8.0, 9.0, 10.0]),
            (1, Regime::Head, [12.0, 14.0, 16.0]),
        ] {
            for (k, &meth) in methods.iter().enumerate() {
                rows.push(row(m, meth, reg, Some(e[k])));
            }
        }
        rows.push(row(2, Gt, Regime::Cross, Some(1.0)));
        rows.push(row(2, Profile, Regime::Cross, None));
        rows.push(row(2, Agnostic, Regime::Cross, Some(1.0)));
        let s = summarize(&rows, &methods);
        assert_eq!((s.missions, s.common), (3, 2));
        assert_eq!(s.failures[&Profile], 1);
        assert_eq!(s.failures[&Gt], 0);
        assert_eq!(s.regime_counts[&Some(Regime::Cross)], 0);
        // Tail: profile overhead 12.5 %, saving 10 %, gt saving 20 % → share 0.5.
        let (o, sv, sh) = s.ratios(Some(Regime::Tail), Profile);
        assert!((o.unwrap() - 12.5).abs() < 1e-9);
        assert!((sv.unwrap() - 10.0).abs() < 1e-9);
        assert!((sh.unwrap() - 0.5).abs() < 1e-9);
        // All: means gt 10, profile 11.5, agnostic 13; std of gt = sqrt(8).
        let st = s.stats[&(None, Gt)];
        assert!((st.wh_per_km.0 - 10.0).abs() < 1e-9);
        assert!((st.wh_per_km.1 - 8f64.sqrt()).abs() < 1e-9);
        // Every plan here promised what it flew: no estimate error.
        assert_eq!(st.estimate_pct, (0.0, 0.0, 0.0));
        let md = s.markdown("t");
        assert!(md.contains("3 missions; 2 solved by every method"));
        assert!(md.contains("| all | gt | +0.0 | 0.0 | 0.0 |"), "{md}");
        assert!(md.contains("| profile | 1 | 3 |"));
        let csv = s.csv();
        assert_eq!(csv.lines().count(), 1 + 4 * 3);
    }

    #[test]
    fn energy_estimate_errors_are_hand_computed() {
        // Planned 9 and 12 Wh, flown 10 and 10: errors −10 % and +20 %.
        let mut a = row(0, Method::Ours, Regime::Tail, Some(10.0));
        let mut b = row(1, Method::Ours, Regime::Tail, Some(10.0));
        a.planning_energy_wh = Some(9.0);
        b.planning_energy_wh = Some(12.0);
        let (mean, mae, max) = estimate_errors(&[&a, &b]);
        assert!((mean - 5.0).abs() < 1e-9);
        assert!((mae - 15.0).abs() < 1e-9);
        assert!((max - 20.0).abs() < 1e-9);
        assert!(estimate_errors(&[]).0.is_nan());
    }
}
