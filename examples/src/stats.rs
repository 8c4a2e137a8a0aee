//! The statistics of a within-subject experiment: one-way repeated-measures ANOVA and Bonferroni-
//! corrected paired t-tests (distributions from statrs).

use serde::Serialize;
use statrs::distribution::{ContinuousCDF, FisherSnedecor, StudentsT};

/// Mean and sample standard deviation.
pub fn mean_sd(xs: &[f64]) -> (f64, f64) {
    let n = xs.len() as f64;
    if xs.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let m = xs.iter().sum::<f64>() / n;
    if xs.len() < 2 {
        return (m, 0.0);
    }
    let var = xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0);
    (m, var.sqrt())
}

/// A one-way repeated-measures ANOVA.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct RmAnova {
    /// F statistic of the condition effect.
    pub f: f64,
    /// Degrees of freedom of the conditions (k - 1).
    pub df_conditions: f64,
    /// Degrees of freedom of the error ((n - 1)(k - 1)).
    pub df_error: f64,
    /// p-value.
    pub p: f64,
    /// Partial eta squared: SS_conditions / (SS_conditions + SS_error).
    pub partial_eta_squared: f64,
}

/// `data[subject][condition]`: every subject measured in every condition.
pub fn rm_anova(data: &[Vec<f64>]) -> Option<RmAnova> {
    let n = data.len();
    let k = data.first()?.len();
    if n < 2 || k < 2 || data.iter().any(|r| r.len() != k) {
        return None;
    }
    let grand = data.iter().flatten().sum::<f64>() / (n * k) as f64;
    let cond_mean = |c: usize| data.iter().map(|r| r[c]).sum::<f64>() / n as f64;
    let subj_mean = |s: usize| data[s].iter().sum::<f64>() / k as f64;
    let ss_c = n as f64 * (0..k).map(|c| (cond_mean(c) - grand).powi(2)).sum::<f64>();
    let ss_s = k as f64 * (0..n).map(|s| (subj_mean(s) - grand).powi(2)).sum::<f64>();
    let ss_t: f64 = data.iter().flatten().map(|y| (y - grand).powi(2)).sum();
    let ss_e = (ss_t - ss_c - ss_s).max(0.0);
    let (df_c, df_e) = ((k - 1) as f64, ((n - 1) * (k - 1)) as f64);
    let f = (ss_c / df_c) / (ss_e / df_e);
    let p = FisherSnedecor::new(df_c, df_e)
        .ok()
        .map_or(f64::NAN, |d| 1.0 - d.cdf(f));
    Some(RmAnova {
        f,
        df_conditions: df_c,
        df_error: df_e,
        p,
        partial_eta_squared: ss_c / (ss_c + ss_e),
    })
}

/// A paired comparison of two conditions.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Paired {
    /// First condition.
    pub a: String,
    /// Second condition.
    pub b: String,
    /// Mean of a - b.
    pub mean_difference: f64,
    /// t statistic.
    pub t: f64,
    /// Degrees of freedom (n - 1).
    pub df: f64,
    /// Two-sided p-value, Bonferroni-corrected (times the number of comparisons, at most 1).
    pub p_bonferroni: f64,
    /// Cohen's d_z: mean difference over the standard deviation of the differences.
    pub cohens_dz: f64,
}

/// Paired t-tests between every pair of conditions, Bonferroni-corrected.
pub fn bonferroni_pairs(data: &[Vec<f64>], names: &[&str]) -> Vec<Paired> {
    let k = names.len();
    let pairs: Vec<(usize, usize)> = (0..k)
        .flat_map(|i| ((i + 1)..k).map(move |j| (i, j)))
        .collect();
    let m = pairs.len() as f64;
    pairs
        .into_iter()
        .map(|(i, j)| {
            let d: Vec<f64> = data.iter().map(|r| r[i] - r[j]).collect();
            let (md, sd) = mean_sd(&d);
            let n = d.len() as f64;
            let t = md / (sd / n.sqrt());
            let df = n - 1.0;
            let p = StudentsT::new(0.0, 1.0, df)
                .ok()
                .map_or(f64::NAN, |dist| 2.0 * (1.0 - dist.cdf(t.abs())));
            Paired {
                a: names[i].to_owned(),
                b: names[j].to_owned(),
                mean_difference: md,
                t,
                df,
                p_bonferroni: (p * m).min(1.0),
                cohens_dz: md / sd,
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn anova_of_a_hand_computed_case() {
        // 4 subjects x 3 conditions. Grand mean 5; condition means 3, 5, 7; subject means 4, 5, 5, 6.
        let data = vec![
            vec![2.0, 4.0, 6.0],
            vec![3.0, 5.0, 7.0],
            vec![4.0, 4.0, 7.0],
            vec![3.0, 7.0, 8.0],
        ];
        let a = rm_anova(&data).unwrap();
        // SS_c = 4 (4 + 0 + 4) = 32; SS_s = 3 (1 + 0 + 0 + 1) = 6; SS_t = 42; SS_e = 4.
        // F = (32 / 2) / (4 / 6) = 24 with (2, 6) degrees of freedom. For d1 = 2 the tail is exact:
        // P(F > f) = (1 + 2 f / d2)^(-d2 / 2) = 9^-3 = 1 / 729.
        assert!((a.f - 24.0).abs() < 1e-12, "{a:?}");
        assert_eq!((a.df_conditions, a.df_error), (2.0, 6.0));
        assert!((a.p - 1.0 / 729.0).abs() < 1e-9, "{}", a.p);
        assert!((a.partial_eta_squared - 32.0 / 36.0).abs() < 1e-12);
    }

    #[test]
    fn paired_t_of_a_hand_computed_case() {
        // Differences 1, 2, 3: mean 2, sd 1, t = 2 / (1 / sqrt 3) = 3.4641, df 2. For df 2 the tail
        // is exact: P(|T| > t) = 1 - t / sqrt(t^2 + 2) = 0.074180.
        let data = vec![vec![2.0, 1.0], vec![4.0, 2.0], vec![6.0, 3.0]];
        let p = bonferroni_pairs(&data, &["a", "b"]);
        assert_eq!(p.len(), 1);
        assert!((p[0].t - 3.464_101_6).abs() < 1e-6);
        assert!(
            (p[0].p_bonferroni - (1.0 - 12f64.sqrt() / 14f64.sqrt())).abs() < 1e-9,
            "{}",
            p[0].p_bonferroni
        );
        assert!(
            rm_anova(&[vec![1.0, 2.0]]).is_none(),
            "one subject is not an experiment"
        );
    }
}
