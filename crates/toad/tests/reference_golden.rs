//! BM, C_comf and C_anchor against golden values computed independently in Python by
//! fixtures/reference/make_golden.py (the public reference's formulas, another formulation).
use serde_json::Value;
use toad::{Control, Horizon, KinematicModel, Objective};

fn load() -> Value {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../fixtures/reference/golden.json"
    );
    serde_json::from_str(&std::fs::read_to_string(path).expect("golden.json")).unwrap()
}

fn controls(v: &Value) -> Vec<Control> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|c| Control::new(c[0].as_f64().unwrap(), c[1].as_f64().unwrap()))
        .collect()
}

#[test]
fn rollout_comfort_and_anchor_match_the_independent_computation() {
    let golden = load();
    let cases = golden["cases"].as_array().unwrap();
    assert_eq!(cases.len(), 64);
    for (i, case) in cases.iter().enumerate() {
        let u = controls(&case["controls"]);
        let anchor = controls(&case["anchor"]);
        let dt = case["dt"].as_f64().unwrap();
        let v0 = case["v0"].as_f64().unwrap();
        let model = KinematicModel::new(Horizon::new(u.len(), dt).unwrap());
        let rollout = model.rollout(&u, v0).unwrap();
        for (k, (p, g)) in rollout
            .poses()
            .iter()
            .zip(case["poses"].as_array().unwrap())
            .enumerate()
        {
            let g: Vec<f64> = g
                .as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap())
                .collect();
            let scale = 1.0 + g[0].abs() + g[1].abs();
            assert!(
                (p.x - g[0]).abs() < 1e-12 * scale,
                "case {i} step {k} x: {} vs {}",
                p.x,
                g[0]
            );
            assert!(
                (p.y - g[1]).abs() < 1e-12 * scale,
                "case {i} step {k} y: {} vs {}",
                p.y,
                g[1]
            );
            assert!(
                (p.heading - g[2]).abs() < 1e-12,
                "case {i} step {k} heading"
            );
        }
        for (v, g) in rollout
            .speeds()
            .iter()
            .zip(case["speeds"].as_array().unwrap())
        {
            assert!((v - g.as_f64().unwrap()).abs() < 1e-12, "case {i} speed");
        }
        let last = Control::new(case["past_accel"].as_f64().unwrap(), 0.0);
        let profile = model.comfort_profile(&u, v0, last).unwrap();
        let c_comf = Objective::default().comfort_cost(&profile);
        let expected = case["comfort_cost"].as_f64().unwrap();
        // The reference adds 1e-8 under the jerk root; that moves C_comf by < 1e-7 relative.
        assert!(
            (c_comf - expected).abs() <= 1e-7 * (1.0 + expected),
            "case {i}: C_comf {c_comf} vs {expected}"
        );
        let c_anchor = toad::anchor_cost(&u, &anchor);
        let expected = case["anchor_cost"].as_f64().unwrap();
        assert!(
            (c_anchor - expected).abs() < 1e-12 * (1.0 + expected),
            "case {i}: C_anchor"
        );
    }
    // The set exercises what it should: some cases violate the limits, some stop the car.
    assert!(
        cases
            .iter()
            .filter(|c| c["comfort_cost"].as_f64().unwrap() > 1.0)
            .count()
            >= 8
    );
    assert!(cases.iter().any(|c| {
        c["speeds"]
            .as_array()
            .unwrap()
            .iter()
            .any(|v| v.as_f64().unwrap() == 0.0)
    }));
}
