# Prometheus for docker/compose.yaml (profile "monitoring"): scrapes both
# replicas' /metrics on the compose network and loads the alert rules.
# Checked by scripts/check-monitoring.sh (`promtool check config`); run by
# `docker/compose-local.sh --monitoring`, which asks Prometheus's HTTP API
# that both targets are up.
global:
  scrape_interval: 5s
  evaluation_interval: 15s

rule_files:
  - /etc/prometheus/rules.yml

scrape_configs:
  - job_name: plpp
    metrics_path: /metrics
    static_configs:
      - targets: ["plpp-1:8080", "plpp-2:8080"]
