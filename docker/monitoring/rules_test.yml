# `promtool test rules rules_test.yml` (scripts/check-monitoring.sh): for
# each alert, series that make it fire and series that do not, evaluated
# before and after its `for:`. Instances: a fires, b does not.
rule_files:
  - rules.yml

evaluation_interval: 15s

# The recording rules first at every step, so that an alert reads this
# step's drift (without an order promtool evaluates the groups in a random
# one, and the alerts' values differ from run to run).
group_eval_order:
  - plpp-records
  - plpp

tests:
  # PlppDown: a stops answering at 30 s; b answers throughout.
  - interval: 15s
    input_series:
      - series: 'up{job="plpp", instance="a:8080"}'
        values: "1 1 0x10"
      - series: 'up{job="plpp", instance="b:8080"}'
        values: "1x12"
    alert_rule_test:
      - eval_time: 1m
        alertname: PlppDown
        exp_alerts: []
      - eval_time: 2m
        alertname: PlppDown
        exp_alerts:
          - exp_labels: {severity: critical, job: plpp, instance: "a:8080"}
            exp_annotations:
              summary: "plpp a:8080 is down"
              description: "Prometheus has not scraped a:8080 for over a minute."

  # PlppNotReady: a is unready from 15 s on; b warms up for 45 s, then is
  # ready (under a minute: no alert).
  - interval: 15s
    input_series:
      - series: 'plpp_ready{job="plpp", instance="a:8080"}'
        values: "1 0x12"
      - series: 'plpp_ready{job="plpp", instance="b:8080"}'
        values: "0 0 0 0 1x9"
    alert_rule_test:
      - eval_time: 1m
        alertname: PlppNotReady
        exp_alerts: []
      - eval_time: 3m
        alertname: PlppNotReady
        exp_alerts:
          - exp_labels: {severity: warning, job: plpp, instance: "a:8080"}
            exp_annotations:
              summary: "plpp a:8080 not ready for over a minute"
              description: "/readyz has answered 503 for over a minute (warming up, draining or GDC workers stalled: the body says which)."

  # PlppQueueRejections: a refuses 2 requests/s (queue_full 1.5, gdc_full
  # 0.5); b refuses one in 15 s; c drops 5/s past their deadline, which is
  # not a refusal for a full queue.
  - interval: 15s
    input_series:
      - series: 'plpp_dropped_total{job="plpp", instance="a:8080", reason="queue_full"}'
        values: "0+22.5x80"
      - series: 'plpp_dropped_total{job="plpp", instance="a:8080", reason="gdc_full"}'
        values: "0+7.5x80"
      - series: 'plpp_dropped_total{job="plpp", instance="b:8080", reason="queue_full"}'
        values: "0+1x80"
      - series: 'plpp_dropped_total{job="plpp", instance="c:8080", reason="deadline"}'
        values: "0+75x80"
    alert_rule_test:
      - eval_time: 4m
        alertname: PlppQueueRejections
        exp_alerts: []
      - eval_time: 15m
        alertname: PlppQueueRejections
        exp_alerts:
          - exp_labels: {severity: warning, instance: "a:8080"}
            exp_annotations:
              summary: "plpp a:8080 refuses 2 requests/s for a full queue"
              description: "More than one request in five seconds refused (queue_full or gdc_full) over 5 minutes: add replicas or raise --queue-capacity."

  # PlppLatencyHigh: a's Estimate answers all take 20-40 s (p99 39.8 s);
  # b's take under 1 s.
  - interval: 15s
    input_series:
      - series: 'plpp_request_seconds_bucket{job="plpp", instance="a:8080", method="Estimate", le="1"}'
        values: "0x80"
      - series: 'plpp_request_seconds_bucket{job="plpp", instance="a:8080", method="Estimate", le="20"}'
        values: "0x80"
      - series: 'plpp_request_seconds_bucket{job="plpp", instance="a:8080", method="Estimate", le="40"}'
        values: "0+10x80"
      - series: 'plpp_request_seconds_bucket{job="plpp", instance="a:8080", method="Estimate", le="+Inf"}'
        values: "0+10x80"
      - series: 'plpp_request_seconds_bucket{job="plpp", instance="b:8080", method="Estimate", le="1"}'
        values: "0+10x80"
      - series: 'plpp_request_seconds_bucket{job="plpp", instance="b:8080", method="Estimate", le="20"}'
        values: "0+10x80"
      - series: 'plpp_request_seconds_bucket{job="plpp", instance="b:8080", method="Estimate", le="40"}'
        values: "0+10x80"
      - series: 'plpp_request_seconds_bucket{job="plpp", instance="b:8080", method="Estimate", le="+Inf"}'
        values: "0+10x80"
    alert_rule_test:
      - eval_time: 8m
        alertname: PlppLatencyHigh
        exp_alerts: []
      - eval_time: 18m
        alertname: PlppLatencyHigh
        exp_alerts:
          - exp_labels: {severity: warning, instance: "a:8080", method: Estimate}
            exp_annotations:
              summary: "plpp a:8080 Estimate p99 is 39.8s"
              description: "The 99th percentile of plpp_request_seconds has been above 20 s for 10 minutes."

  # PlppBiasDrift: a day at a steady bias, then at 25 h a's 40-50 m bias
  # moves by +1.6 m (bound 1.0) and its 20-30 m bias by +0.6 m (bound 0.5);
  # b's 10-20 m bias moves by +0.2 m (bound 0.3) and its 40-50 m bias stays.
  - interval: 10m
    input_series:
      - series: 'plpp_stereo_lidar_bias_ewma_metres{job="plpp", instance="a:8080", range="40-50"}'
        values: "-4x150 -2.4x30"
      - series: 'plpp_stereo_lidar_bias_ewma_metres{job="plpp", instance="a:8080", range="20-30"}'
        values: "-0.8x150 -0.2x30"
      - series: 'plpp_stereo_lidar_bias_ewma_metres{job="plpp", instance="b:8080", range="10-20"}'
        values: "-0.2x150 0x30"
      - series: 'plpp_stereo_lidar_bias_ewma_metres{job="plpp", instance="b:8080", range="40-50"}'
        values: "-4x180"
    alert_rule_test:
      - eval_time: 24h
        alertname: PlppBiasDrift
        exp_alerts: []
      - eval_time: 27h
        alertname: PlppBiasDrift
        exp_alerts:
          - exp_labels: {severity: warning, job: plpp, instance: "a:8080", range: "40-50"}
            exp_annotations:
              summary: "plpp a:8080 stereo bias moved 1.53 m at 40-50 m"
              description: "The stereo-minus-LiDAR bias in the 40-50 m bin has moved past its bound against the day before, for 30 minutes: check the stereo rig's calibration."
          - exp_labels: {severity: warning, job: plpp, instance: "a:8080", range: "20-30"}
            exp_annotations:
              summary: "plpp a:8080 stereo bias moved 0.58 m at 20-30 m"
              description: "The stereo-minus-LiDAR bias in the 20-30 m bin has moved past its bound against the day before, for 30 minutes: check the stereo rig's calibration."

  # PlppRigDrift: a day at a steady estimate, then at 25 h a's offset moves
  # by +0.5 px (bound 0.3); b's scale moves by -0.005 (bound 0.01) and its
  # offset by +0.1 px: no alert for b.
  - interval: 10m
    input_series:
      - series: 'plpp_rig_disparity_offset_px_ewma{job="plpp", instance="a:8080"}'
        values: "0.4x150 0.9x30"
      - series: 'plpp_rig_fb_scale_ewma{job="plpp", instance="a:8080"}'
        values: "1x180"
      - series: 'plpp_rig_disparity_offset_px_ewma{job="plpp", instance="b:8080"}'
        values: "0.4x150 0.5x30"
      - series: 'plpp_rig_fb_scale_ewma{job="plpp", instance="b:8080"}'
        values: "1x150 0.995x30"
    alert_rule_test:
      - eval_time: 24h
        alertname: PlppRigDrift
        exp_alerts: []
      - eval_time: 27h
        alertname: PlppRigDrift
        exp_alerts:
          - exp_labels: {severity: warning, job: plpp, instance: "a:8080"}
            exp_annotations:
              summary: "plpp a:8080 rig estimate moved by 0.479"
              description: "The stereo rig's disparity offset (bound 0.3 px) or focal-baseline scale (bound 0.01) estimated from the landmarks has moved against the day before, for 30 minutes: check the rig's calibration."

  # PlppCorrectionHarms: client a's 30-40 m average sits at +5% for 30
  # minutes (fires after 15); b's gains (-30%) do not; c is at +5% for 10
  # minutes only (under `for`); a's 60-70 m bin is outside the ranges
  # the rule watches.
  - interval: 1m
    input_series:
      - series: 'plpp_self_check_change_ewma{job="plpp", instance="a:8080", range="30-40", client="drive-a"}'
        values: "-0.2x4 0.05x30"
      - series: 'plpp_self_check_change_ewma{job="plpp", instance="a:8080", range="60-70", client="drive-a"}'
        values: "0.2x34"
      - series: 'plpp_self_check_change_ewma{job="plpp", instance="a:8080", range="30-40", client="drive-b"}'
        values: "-0.3x34"
      - series: 'plpp_self_check_change_ewma{job="plpp", instance="a:8080", range="20-30", client="drive-c"}'
        values: "0.05x10 -0.2x24"
    alert_rule_test:
      - eval_time: 12m
        alertname: PlppCorrectionHarms
        exp_alerts: []
      - eval_time: 25m
        alertname: PlppCorrectionHarms
        exp_alerts:
          - exp_labels: {severity: warning, job: plpp, instance: "a:8080", range: "30-40", client: drive-a}
            exp_annotations:
              summary: "plpp a:8080: the correction makes 30-40 m worse for client drive-a (5%)"
              description: "For 15 minutes the self-check's moving average for client drive-a says GDC raises the median depth error at 30-40 m: check that client's LiDAR (extrinsics, timing, beams) or send its requests with gdc=false for that range's users. Advisory: the self-check ranks ranges only in part as the truth does."
