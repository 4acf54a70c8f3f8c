//! Plain-text (Markdown) tables in the paper's layouts: per image × method "MAE/MSE" cells
//! (Tables 6–7) and per-method mean / std rows (Table 5).

use super::runner::EvalReport;

/// Rows = images, columns = methods, cells "MAE/MSE" with three decimals.
pub fn per_image_table(report: &EvalReport) -> String {
    method_columns(
        report,
        "Image",
        report.images.iter().map(|im| {
            let cells = im.runs.iter().map(|r| format!("{:.3}/{:.3}", r.mae, r.mse));
            (format!("{} ({})", im.id, im.kind), cells.collect())
        }),
    )
}

/// One row per method: MAE mean / std, MSE mean / std, mean seconds per image.
pub fn summary_table(report: &EvalReport) -> String {
    let header: Vec<String> = [
        "Method", "MAE mean", "MAE std", "MSE mean", "MSE std", "s/image",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    let rows: Vec<Vec<String>> = report
        .summary
        .iter()
        .map(|s| {
            vec![
                s.paper_name.clone(),
                format!("{:.3}", s.mae_mean),
                format!("{:.3}", s.mae_std),
                format!("{:.3}", s.mse_mean),
                format!("{:.3}", s.mse_std),
                format!("{:.3}", s.seconds_mean),
            ]
        })
        .collect();
    markdown(&header, &rows)
}

/// Rows = image kinds, columns = methods, cells "MAE/MSE" means over the kind's images.
pub fn kind_table(report: &EvalReport) -> String {
    group_table(report, "Kind", &report.by_kind)
}

/// Rows = camera conditions (clean, noise, jpeg, noise+jpeg), columns = methods, cells
/// "MAE/MSE" means over the condition's images.
pub fn condition_table(report: &EvalReport) -> String {
    group_table(report, "Condition", &report.by_condition)
}

fn group_table(report: &EvalReport, title: &str, groups: &[super::runner::KindSummary]) -> String {
    method_columns(
        report,
        title,
        groups.iter().map(|k| {
            let cells = k.mae_mean.iter().zip(&k.mse_mean);
            let cells = cells.map(|(a, b)| format!("{a:.3}/{b:.3}"));
            (format!("{} ({})", k.kind, k.images), cells.collect())
        }),
    )
}

/// Rows = bins of the true radius (with their share of the pixels), columns = methods, cells
/// "MAE/bias" pooled over the bin's pixels: where each method errs, and which way.
pub fn radius_table(report: &EvalReport) -> String {
    method_columns(
        report,
        "True r (pixels)",
        report.by_radius.iter().map(|b| {
            let cells = b.mae.iter().zip(&b.bias);
            let cells = cells.map(|(m, d)| format!("{m:.3}/{d:+.3}"));
            (
                format!("{} ({:.0} %)", b.bin, 100.0 * b.share),
                cells.collect(),
            )
        }),
    )
}

/// Rows = methods, each confidence cue then the method's oracle: MAE of the most confident
/// 10 %, 20 %, … 100 % of the pixels (means over the images), the area between curve and
/// oracle (AUSE), and the ratio of the top half's MAE to the MAE of all pixels. Empty without
/// a confidence.
pub fn sparsification_table(report: &EvalReport) -> String {
    if report.summary.iter().all(|s| s.sparsification.is_empty()) {
        return String::new();
    }
    let mut header = vec!["Method".to_string(), "Confidence".to_string()];
    header.extend(
        crate::confidence::SPARSIFICATION_FRACTIONS
            .iter()
            .map(|x| format!("{:.0} %", 100.0 * x)),
    );
    header.extend(["AUSE".to_string(), "50 %/all".to_string()]);
    let cells = |name: &str, cue: &str, curve: &[f64], ause: String, ratio: f64| -> Vec<String> {
        [name.to_string(), cue.to_string()]
            .into_iter()
            .chain(curve.iter().map(|v| format!("{v:.3}")))
            .chain([ause, format!("{ratio:.2}")])
            .collect()
    };
    let mut rows = Vec::new();
    for s in &report.summary {
        for (sp, cue) in s.sparsification.iter().zip(&report.confidence) {
            rows.push(cells(
                &s.paper_name,
                &cue.to_string(),
                &sp.curve,
                format!("{:.3}", sp.ause),
                sp.half_ratio(),
            ));
        }
        if let Some(sp) = s.sparsification.first() {
            rows.push(cells(
                &s.paper_name,
                "oracle",
                &sp.oracle,
                "0".to_string(),
                sp.oracle[4] / sp.oracle[9],
            ));
        }
    }
    markdown(&header, &rows)
}

/// A table whose first column is `first` (one label per row) and whose other columns are the
/// report's methods, one cell each.
fn method_columns(
    report: &EvalReport,
    first: &str,
    rows: impl Iterator<Item = (String, Vec<String>)>,
) -> String {
    let mut header = vec![first.to_string()];
    header.extend(report.methods.iter().map(|m| m.paper_name().to_string()));
    let rows: Vec<Vec<String>> = rows
        .map(|(label, cells)| std::iter::once(label).chain(cells).collect())
        .collect();
    markdown(&header, &rows)
}

/// A Markdown table with padded columns (readable as plain text too).
pub(crate) fn markdown(header: &[String], rows: &[Vec<String>]) -> String {
    let cols = header.len();
    let mut width: Vec<usize> = header.iter().map(|h| h.chars().count()).collect();
    for row in rows {
        for (c, cell) in row.iter().enumerate().take(cols) {
            width[c] = width[c].max(cell.chars().count());
        }
    }
    let line = |cells: &[String]| -> String {
        let parts: Vec<String> = cells
            .iter()
            .zip(&width)
            .map(|(c, &w)| format!("{c}{}", " ".repeat(w - c.chars().count())))
            .collect();
        format!("| {} |\n", parts.join(" | "))
    };
    let mut out = line(header);
    let rule: Vec<String> = width.iter().map(|&w| "-".repeat(w)).collect();
    out.push_str(&format!("|-{}-|\n", rule.join("-|-")));
    for row in rows {
        out.push_str(&line(row));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::runner::{ImageResult, KindSummary, MethodRun, MethodSummary, RadiusSummary};
    use crate::Method;

    #[test]
    fn tables_have_one_row_per_image_and_method() {
        let run = |method, mae, mse| MethodRun {
            method,
            mae,
            mse,
            seconds: 0.5,
            by_radius: Default::default(),
            sparsification: Vec::new(),
        };
        let report = EvalReport {
            dataset: "d".into(),
            name: "n".into(),
            split: "test".into(),
            methods: vec![Method::Ml1, Method::Ml],
            likelihood: Default::default(),
            confidence: vec![crate::confidence::Cue::Combined],
            images: vec![ImageResult {
                id: "0001".into(),
                kind: "uniform".into(),
                condition: None,
                runs: vec![run(Method::Ml1, 0.4414, 0.2761), run(Method::Ml, 0.3, 0.2)],
            }],
            summary: vec![MethodSummary {
                method: Method::Ml,
                paper_name: "ML_2oris".into(),
                images: 1,
                mae_mean: 0.3,
                mae_std: 0.0,
                mse_mean: 0.2,
                mse_std: 0.0,
                seconds_mean: 0.5,
                sparsification: vec![crate::eval::Sparsification {
                    curve: (1..=10).map(|i| 0.03 * i as f64).collect(),
                    oracle: (1..=10).map(|i| 0.01 * i as f64 * i as f64 * 0.3).collect(),
                    ause: 0.05,
                }],
            }],
            by_kind: vec![KindSummary {
                kind: "uniform".into(),
                images: 1,
                mae_mean: vec![0.4414, 0.3],
                mse_mean: vec![0.2761, 0.2],
            }],
            by_condition: Vec::new(),
            by_radius: vec![RadiusSummary {
                bin: "< 1".into(),
                share: 0.25,
                mae: vec![0.4, 0.35],
                bias: vec![0.4, -0.05],
                mse: vec![0.2, 0.15],
            }],
        };
        let t = per_image_table(&report);
        assert!(t.contains("ML_1ori") && t.contains("ML_2oris"));
        assert!(
            t.contains("| 0001 (uniform) | 0.441/0.276 | 0.300/0.200"),
            "{t}"
        );
        assert_eq!(t.lines().count(), 3);
        let s = summary_table(&report);
        assert!(s.contains("| ML_2oris | 0.300    | 0.000"), "{s}");
        let r = radius_table(&report);
        assert!(
            r.contains("| < 1 (25 %)      | 0.400/+0.400 | 0.350/-0.050 |"),
            "{r}"
        );
        let sp = sparsification_table(&report);
        assert!(sp.contains("| ML_2oris | combined   | 0.030 "), "{sp}");
        assert!(sp.contains("| 0.050 | 0.50 "), "{sp}");
        assert_eq!(sp.lines().count(), 4, "{sp}");
        let k = kind_table(&report);
        assert!(
            k.contains("| uniform (1) | 0.441/0.276 | 0.300/0.200"),
            "{k}"
        );
    }
}
