# Prometheus from Debian's package, with plpp's scrape configuration and
# alert rules: the "prometheus" service of docker/compose.yaml (profile
# monitoring).
#
#   docker build -t plpp-prometheus:local docker/monitoring
#
# Runs as nobody (65534, numeric so that a runtime can tell it is not
# root) with a read-only root: the time series database goes to
# /tmp/prometheus (/tmp is a tmpfs in compose.yaml, as for the other
# services: the data lives as long as the container).
FROM debian:bookworm-slim
RUN apt-get update \
    && apt-get install -y --no-install-recommends prometheus \
    && rm -rf /var/lib/apt/lists/*
COPY prometheus.yml rules.yml /etc/prometheus/
USER 65534:65534
EXPOSE 9090
ENTRYPOINT ["/usr/bin/prometheus"]
CMD ["--config.file=/etc/prometheus/prometheus.yml", "--storage.tsdb.path=/tmp/prometheus", "--web.listen-address=:9090"]
