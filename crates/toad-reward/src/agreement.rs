//! How much two rewards agree on the order of the same trajectories (Spearman's ρ): what a
//! learned scorer is judged by against the true metric, and a cheaper export of a head against
//! its reference.

/// Spearman's rank correlation of `a` and `b` (equal lengths), ties given their mean rank;
/// `None` when either side is constant (no order to agree on). Values are ordered by
/// `f64::total_cmp`, so a NaN ranks above every number.
pub fn spearman(a: &[f64], b: &[f64]) -> Option<f64> {
    assert_eq!(a.len(), b.len(), "spearman: two rankings of the same items");
    let (ra, rb) = (ranks(a), ranks(b));
    let n = a.len() as f64;
    let (ma, mb) = (ra.iter().sum::<f64>() / n, rb.iter().sum::<f64>() / n);
    let (mut cov, mut va, mut vb) = (0.0, 0.0, 0.0);
    for (x, y) in ra.iter().zip(&rb) {
        cov += (x - ma) * (y - mb);
        va += (x - ma).powi(2);
        vb += (y - mb).powi(2);
    }
    (va > 0.0 && vb > 0.0).then(|| cov / (va * vb).sqrt())
}

/// Ranks from 0 in `total_cmp` order, ties sharing their mean rank.
pub fn ranks(values: &[f64]) -> Vec<f64> {
    let mut order: Vec<usize> = (0..values.len()).collect();
    order.sort_by(|&a, &b| values[a].total_cmp(&values[b]));
    let mut out = vec![0.0; values.len()];
    let mut start = 0;
    while start < order.len() {
        let mut end = start + 1;
        while end < order.len() && values[order[end]].total_cmp(&values[order[start]]).is_eq() {
            end += 1;
        }
        let rank = (start + end - 1) as f64 / 2.0;
        for &i in &order[start..end] {
            out[i] = rank;
        }
        start = end;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_for_any_increasing_map_minus_one_reversed_and_ties_share_ranks() {
        let a = [0.1f64, 0.5, 0.2, 0.9, 0.3];
        let scaled: Vec<f64> = a.iter().map(|x| (3.0 * x).exp() - 7.0).collect();
        assert!((spearman(&a, &scaled).unwrap() - 1.0).abs() < 1e-12);
        let reversed: Vec<f64> = a.iter().map(|x| -x).collect();
        assert!((spearman(&a, &reversed).unwrap() + 1.0).abs() < 1e-12);
        // One swapped pair of five: 1 − 6·2 / (5·24) = 0.9.
        let swapped = [0.1, 0.3, 0.2, 0.9, 0.5];
        assert!((spearman(&a, &swapped).unwrap() - 0.9).abs() < 1e-12);
        assert_eq!(
            spearman(&a, &[1.0; 5]),
            None,
            "a constant side has no order"
        );
        assert_eq!(ranks(&[2.0, 1.0, 2.0, 0.0]), vec![2.5, 1.0, 2.5, 0.0]);
        assert_eq!(ranks(&[5.0; 3]), vec![1.0; 3]);
    }
}
