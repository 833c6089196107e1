# Alert rules for plpp servers scraped by Prometheus (job "plpp", as in
# prometheus.yml). Checked by scripts/check-monitoring.sh: `promtool check
# rules` and `promtool test rules rules_test.yml` (series that fire and
# series that do not); every metric named here must exist on a live
# server's /metrics (tests/e2e/monitoring_names.rs). Keep each expr on one line:
# that test reads `expr:` lines.
#
# The bounds are starting points, not measured service levels: change them
# to your own (docs/service.md, Monitoring, says what each rests on).
groups:
  - name: plpp
    rules:
      - alert: PlppDown
        expr: up{job="plpp"} == 0
        for: 1m
        labels:
          severity: critical
        annotations:
          summary: "plpp {{ $labels.instance }} is down"
          description: "Prometheus has not scraped {{ $labels.instance }} for over a minute."

      # plpp_ready is /readyz as a gauge: 0 while the model warms up (a few
      # seconds), while draining (up to --shutdown-grace-s, 30 s) and while
      # every GDC worker is stuck (--gdc-stall-s); a minute is past all of
      # the normal ones.
      - alert: PlppNotReady
        expr: plpp_ready == 0
        for: 1m
        labels:
          severity: warning
        annotations:
          summary: "plpp {{ $labels.instance }} not ready for over a minute"
          description: "/readyz has answered 503 for over a minute (warming up, draining or GDC workers stalled: the body says which)."

      # Requests refused at once for a full model queue (queue_full) or a
      # full GDC stage (gdc_full): clients are told to come back later
      # (RESOURCE_EXHAUSTED / 429). A few are normal at a burst; a steady
      # rate means too few replicas.
      - alert: PlppQueueRejections
        expr: sum by (instance) (rate(plpp_dropped_total{reason=~"queue_full|gdc_full"}[5m])) > 0.2
        for: 5m
        labels:
          severity: warning
        annotations:
          summary: "plpp {{ $labels.instance }} refuses {{ $value | humanize }} requests/s for a full queue"
          description: "More than one request in five seconds refused (queue_full or gdc_full) over 5 minutes: add replicas or raise --queue-capacity."

      # p99 of the whole request, per method, over 5 minutes. The bound is
      # a 20 s answer: several model runs of the default model on a 2-core
      # CPU, i.e. requests waiting behind a long queue.
      - alert: PlppLatencyHigh
        expr: histogram_quantile(0.99, sum by (instance, method, le) (rate(plpp_request_seconds_bucket[5m]))) > 20
        for: 10m
        labels:
          severity: warning
        annotations:
          summary: "plpp {{ $labels.instance }} {{ $labels.method }} p99 is {{ $value | humanizeDuration }}"
          description: "The 99th percentile of plpp_request_seconds has been above 20 s for 10 minutes."

      # Stereo minus LiDAR per range bin: its moving average over about the
      # last 20 requests with LiDAR (plpp_stereo_lidar_bias_ewma_metres),
      # averaged over the last hour, against its average over the day
      # before. Stereo depth is biased at range even when all is well (it
      # is the change that tells), and a rig whose calibration drifts (the
      # baseline, the rectification) scales its depth: the bias moves by
      # about that fraction of the range. The bounds are about a 2% scale
      # error (measured: docs/service.md, Monitoring); 0-10 m is left out
      # (few 4-beam pixels there, and the smallest shift).
      - alert: PlppBiasDrift
        expr: abs(plpp:stereo_lidar_bias_drift_metres{range="10-20"}) > 0.3 or abs(plpp:stereo_lidar_bias_drift_metres{range=~"20-30|30-40"}) > 0.5 or abs(plpp:stereo_lidar_bias_drift_metres{range=~"40-50|50-60|60-70|70-80"}) > 1.0
        for: 30m
        labels:
          severity: warning
        annotations:
          summary: 'plpp {{ $labels.instance }} stereo bias moved {{ $value | printf "%.2f" }} m at {{ $labels.range }} m'
          description: "The stereo-minus-LiDAR bias in the {{ $labels.range }} m bin has moved past its bound against the day before, for 30 minutes: check the stereo rig's calibration."

      # The rig's own estimate from each request's landmarks (disparity
      # offset, px, and focal-baseline scale; plpp_rig_*_ewma over about
      # the last 20 requests with LiDAR), the last hour against the day
      # before. The absolute values carry the network's own bias at the
      # landmarks, so it is the change that tells. Injected offsets and
      # scales are recovered exactly (tests/rig_self_calibration.rs); the
      # bounds are a 0.3 px offset or a 1% scale (docs/accuracy.md, Rig
      # self-calibration).
      - alert: PlppRigDrift
        expr: abs(plpp:rig_disparity_offset_drift_px) > 0.3 or abs(plpp:rig_fb_scale_drift) > 0.01
        for: 30m
        labels:
          severity: warning
        annotations:
          summary: 'plpp {{ $labels.instance }} rig estimate moved by {{ $value | printf "%.3f" }}'
          description: "The stereo rig's disparity offset (bound 0.3 px) or focal-baseline scale (bound 0.01) estimated from the landmarks has moved against the day before, for 30 minutes: check the rig's calibration."

      # The self-check (options.self_check, on by default): each request
      # with GDC and landmarks runs GDC again with some landmarks held out
      # and scores it at them; plpp_self_check_change_ewma is the moving
      # average of the estimated change of the median error, over about
      # the last 20 requests of one client tag (the x-plpp-client header).
      # Positive means the correction made that range worse at the held-out
      # points. The estimate is advisory and optimistic (it reads gains
      # larger than they are; docs/accuracy.md, Self-check), so a positive
      # average is a strong sign; 0-50 m only, where the check has points.
      - alert: PlppCorrectionHarms
        expr: plpp_self_check_change_ewma{range=~"0-10|10-20|20-30|30-40|40-50"} > 0.01
        for: 15m
        labels:
          severity: warning
        annotations:
          summary: 'plpp {{ $labels.instance }}: the correction makes {{ $labels.range }} m worse for client {{ $labels.client }} ({{ $value | humanizePercentage }})'
          description: "For 15 minutes the self-check's moving average for client {{ $labels.client }} says GDC raises the median depth error at {{ $labels.range }} m: check that client's LiDAR (extrinsics, timing, beams) or send its requests with gdc=false for that range's users. Advisory: the self-check ranks ranges only in part as the truth does."

  - name: plpp-records
    rules:
      # The last hour's bias against the 24 hours before it (m, signed).
      - record: plpp:stereo_lidar_bias_drift_metres
        expr: avg_over_time(plpp_stereo_lidar_bias_ewma_metres[1h]) - avg_over_time(plpp_stereo_lidar_bias_ewma_metres[1d] offset 1h)
      # The rig estimate's last hour against the 24 hours before it.
      - record: plpp:rig_disparity_offset_drift_px
        expr: avg_over_time(plpp_rig_disparity_offset_px_ewma[1h]) - avg_over_time(plpp_rig_disparity_offset_px_ewma[1d] offset 1h)
      - record: plpp:rig_fb_scale_drift
        expr: avg_over_time(plpp_rig_fb_scale_ewma[1h]) - avg_over_time(plpp_rig_fb_scale_ewma[1d] offset 1h)
