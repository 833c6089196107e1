//! The alert rules (docker/monitoring/rules.yml) and the Grafana dashboard
//! (docker/monitoring/dashboard.json) name only metrics, and label values,
//! that a live server exposes on /metrics: neither can drift from the code.
//! A server on the fake backend serves one refused request (no token) and
//! one REST estimate with LiDAR (stages, batch size, GDC, bias gauges)
//! and one REST correct of the scene's true depth (the rig gauges);
//! then its /metrics is checked against every selector.

use crate::support;

use std::collections::{BTreeMap, BTreeSet};

/// One metric selector of an expression: `name{label op "value", ...}`.
#[derive(Debug, PartialEq)]
struct Selector {
    name: String,
    matchers: Vec<(String, String, String)>,
}

/// The `plpp_*` selectors of a PromQL expression (other names, such as
/// Prometheus's own `up`, are not the server's).
fn selectors(expr: &str) -> Vec<Selector> {
    let c: Vec<char> = expr.chars().collect();
    let mut out = Vec::new();
    let mut i = 0;
    let ident_start = |ch: char| ch.is_ascii_alphabetic() || ch == '_' || ch == ':';
    let ident = |ch: char| ch.is_ascii_alphanumeric() || ch == '_' || ch == ':';
    let skip_ws = |mut i: usize| {
        while i < c.len() && c[i].is_whitespace() {
            i += 1;
        }
        i
    };
    let quoted = |i: usize| -> (String, usize) {
        // c[i] is the opening quote; no escapes in these files
        let q = c[i];
        let mut j = i + 1;
        while j < c.len() && c[j] != q {
            j += 1;
        }
        (c[i + 1..j.min(c.len())].iter().collect(), j + 1)
    };
    while i < c.len() {
        let ch = c[i];
        if ch == '"' || ch == '\'' {
            i = quoted(i).1;
            continue;
        }
        if ch == '$' {
            // a Grafana variable ($__rate_interval, $instance)
            i += 1;
            while i < c.len() && ident(c[i]) {
                i += 1;
            }
            continue;
        }
        if !ident_start(ch) || (i > 0 && ident(c[i - 1])) {
            i += 1;
            continue;
        }
        let start = i;
        while i < c.len() && ident(c[i]) {
            i += 1;
        }
        let name: String = c[start..i].iter().collect();
        let j = skip_ws(i);
        let mut matchers = Vec::new();
        if j < c.len() && c[j] == '{' {
            let mut k = j + 1;
            loop {
                k = skip_ws(k);
                if k >= c.len() || c[k] == '}' {
                    break;
                }
                let ls = k;
                while k < c.len() && ident(c[k]) {
                    k += 1;
                }
                let label: String = c[ls..k].iter().collect();
                k = skip_ws(k);
                let os = k;
                while k < c.len() && "=!~".contains(c[k]) {
                    k += 1;
                }
                let op: String = c[os..k].iter().collect();
                k = skip_ws(k);
                let (value, next) = quoted(k);
                matchers.push((label, op, value));
                k = skip_ws(next);
                if k < c.len() && c[k] == ',' {
                    k += 1;
                }
            }
            if name.starts_with("plpp_") {
                i = k + 1;
            }
        }
        if name.starts_with("plpp_") {
            out.push(Selector { name, matchers });
        }
    }
    out
}

/// Series of a Prometheus text exposition: name -> label sets.
fn series(text: &str) -> BTreeMap<String, Vec<BTreeMap<String, String>>> {
    let mut out: BTreeMap<String, Vec<BTreeMap<String, String>>> = BTreeMap::new();
    for line in text
        .lines()
        .filter(|l| !l.starts_with('#') && !l.is_empty())
    {
        let (head, _) = line.rsplit_once(' ').unwrap_or((line, ""));
        let (name, labels) = match head.split_once('{') {
            Some((n, rest)) => (n, rest.trim_end_matches('}')),
            None => (head, ""),
        };
        let mut set = BTreeMap::new();
        for pair in labels.split("\",").filter(|p| !p.is_empty()) {
            if let Some((k, v)) = pair.split_once("=\"") {
                set.insert(
                    k.trim_matches(',').to_string(),
                    v.trim_end_matches('"').to_string(),
                );
            }
        }
        out.entry(name.to_string()).or_default().push(set);
    }
    out
}

/// Labels Prometheus adds to every scraped series itself.
const TARGET_LABELS: [&str; 2] = ["job", "instance"];

/// What a selector names that the scrape lacks (empty: all there). A
/// regex matcher's alternatives (`a|b`) must each exist when they are
/// plain words; values with Grafana variables are not checked.
fn missing(
    sel: &Selector,
    scraped: &BTreeMap<String, Vec<BTreeMap<String, String>>>,
) -> Vec<String> {
    let Some(sets) = scraped.get(&sel.name) else {
        return vec![format!("metric {}", sel.name)];
    };
    let mut out = Vec::new();
    for (label, op, value) in &sel.matchers {
        if TARGET_LABELS.contains(&label.as_str()) || value.contains('$') || op.starts_with('!') {
            continue;
        }
        let wanted: Vec<&str> = match op.as_str() {
            "=" => vec![value.as_str()],
            "=~" if value
                .chars()
                .all(|ch| ch.is_ascii_alphanumeric() || "_-|".contains(ch)) =>
            {
                value.split('|').collect()
            }
            _ => continue,
        };
        for w in wanted {
            if !sets
                .iter()
                .any(|s| s.get(label).map(String::as_str) == Some(w))
            {
                out.push(format!("{}{{{label}=\"{w}\"}}", sel.name));
            }
        }
    }
    out
}

/// The `expr:` values of the rules file. Every expr must be on its line:
/// a block scalar (`expr: |`) would escape this check, so it fails.
fn rule_exprs(yaml: &str) -> Vec<String> {
    let mut out = Vec::new();
    for line in yaml.lines() {
        let t = line.trim_start();
        if let Some(v) = t.strip_prefix("expr:") {
            let v = v.trim();
            assert!(
                !v.starts_with('|') && !v.starts_with('>') && !v.is_empty(),
                "rules.yml: keep each expr on one line: {line}"
            );
            out.push(v.trim_matches(|ch| ch == '"' || ch == '\'').to_string());
        }
    }
    out
}

/// Every `expr` of the dashboard's panels and the templating queries.
fn dashboard_exprs(v: &serde_json::Value, out: &mut Vec<String>) {
    match v {
        serde_json::Value::Object(m) => {
            for (k, x) in m {
                match (k.as_str(), x) {
                    ("expr" | "definition", serde_json::Value::String(s)) => out.push(s.clone()),
                    ("query", serde_json::Value::String(s)) if s.contains("plpp_") => {
                        out.push(s.clone())
                    }
                    _ => dashboard_exprs(x, out),
                }
            }
        }
        serde_json::Value::Array(a) => a.iter().for_each(|x| dashboard_exprs(x, out)),
        _ => {}
    }
}

fn read(path: &str) -> String {
    std::fs::read_to_string(support::root().join(path)).unwrap_or_else(|e| panic!("{path}: {e}"))
}

#[test]
fn selectors_are_read_out_of_promql() {
    let s = selectors(
        r#"sum by (instance) (rate(plpp_dropped_total{reason=~"queue_full|gdc_full", job="plpp"}[5m])) > 0.2 and up{job="plpp"} == 0"#,
    );
    assert_eq!(
        s,
        vec![Selector {
            name: "plpp_dropped_total".into(),
            matchers: vec![
                ("reason".into(), "=~".into(), "queue_full|gdc_full".into()),
                ("job".into(), "=".into(), "plpp".into()),
            ],
        }]
    );
    let s = selectors(
        r#"histogram_quantile(0.99, sum by (le) (rate(plpp_stage_seconds_bucket{stage="gdc",instance=~"$instance"}[$__rate_interval]))) / plpp_ready"#,
    );
    let names: Vec<_> = s.iter().map(|s| s.name.as_str()).collect();
    assert_eq!(names, ["plpp_stage_seconds_bucket", "plpp_ready"]);
    // a misspelt metric or label value is reported
    let scraped = series("plpp_dropped_total{reason=\"queue_full\"} 0\nplpp_ready 1\n");
    let sel = &selectors(r#"plpp_dropped_total{reason=~"queue_full|gdc_ful"} + plpp_redy"#);
    assert_eq!(
        missing(&sel[0], &scraped),
        ["plpp_dropped_total{reason=\"gdc_ful\"}"]
    );
    assert_eq!(missing(&sel[1], &scraped), ["metric plpp_redy"]);
}

#[tokio::test]
async fn every_metric_in_the_rules_and_the_dashboard_exists() {
    const TOKEN: &str = "monitoring-names-test-token";
    let s = support::start_fake(Default::default(), |c| c.auth_token = Some(TOKEN.into())).await;
    let http = reqwest::Client::new();
    let f = support::synthetic_frame();
    let url = format!("http://{}/v1/estimate", s.http_addr);
    // refused: plpp_auth_refused_total
    let r = support::post_form(&http, &url, support::form(&f, true, None)).await;
    assert_eq!(r.status(), 401);
    let r = http
        .post(&url)
        .bearer_auth(TOKEN)
        .multipart(support::form(&f, true, Some(r#"{"simulate_beams": 4}"#)))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200, "{}", r.text().await.unwrap());
    // a Correct of depth that matches the scene: the rig estimate gauges
    let scene = plpp::synthetic::render_frame(1241, 376).unwrap();
    let r = http
        .post(format!("http://{}/v1/correct", s.http_addr))
        .bearer_auth(TOKEN)
        .multipart(support::correct_form(&f, &scene.truth.to_npy()))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200, "{}", r.text().await.unwrap());
    let text = support::metrics_with_token(&http, &format!("http://{}", s.http_addr), TOKEN).await;
    let scraped = series(&text);

    let mut exprs: Vec<(String, String)> = rule_exprs(&read("docker/monitoring/rules.yml"))
        .into_iter()
        .map(|e| ("rules.yml".to_string(), e))
        .collect();
    assert!(exprs.len() >= 5, "rules.yml has {} exprs", exprs.len());
    let dash: serde_json::Value =
        serde_json::from_str(&read("docker/monitoring/dashboard.json")).unwrap();
    let mut d = Vec::new();
    dashboard_exprs(&dash, &mut d);
    assert!(d.len() >= 10, "dashboard.json has {} exprs", d.len());
    exprs.extend(d.into_iter().map(|e| ("dashboard.json".to_string(), e)));

    let mut named = BTreeSet::new();
    let mut problems = Vec::new();
    for (file, e) in &exprs {
        for sel in selectors(e) {
            named.insert(sel.name.clone());
            for m in missing(&sel, &scraped) {
                problems.push(format!("{file}: {m} (in {e})"));
            }
        }
    }
    assert!(
        problems.is_empty(),
        "named but not on /metrics:\n{}\n\n/metrics:\n{text}",
        problems.join("\n")
    );
    // the checks above saw the metrics the rules rest on
    for want in [
        "plpp_ready",
        "plpp_dropped_total",
        "plpp_request_seconds_bucket",
        "plpp_stereo_lidar_bias_ewma_metres",
        "plpp_rig_disparity_offset_px_ewma",
        "plpp_rig_fb_scale_ewma",
        "plpp_stage_seconds_bucket",
        "plpp_gdc_busy_workers",
        "plpp_queue_depth",
    ] {
        assert!(named.contains(want), "no expr names {want}: {named:?}");
    }
    s.shutdown();
    s.wait().await.unwrap();
}
