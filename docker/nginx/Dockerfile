# The lb of docker/compose.yaml: nginx from Debian, REST on 8080 and gRPC
# (HTTP/2, grpc_pass) on 50051 in front of the plpp replicas.
#
#   docker build -t plpp-nginx:local docker/nginx
#
# Runs as www-data with a read-only root: pid, temp files and logs go to
# /tmp (a tmpfs in compose.yaml) and the standard streams (nginx.conf).
FROM debian:bookworm-slim
RUN apt-get update \
    && apt-get install -y --no-install-recommends nginx \
    && rm -rf /var/lib/apt/lists/* /etc/nginx/sites-enabled/* /etc/nginx/conf.d/*
COPY nginx.conf /etc/nginx/nginx.conf
# www-data (uid and gid 33 in Debian), numeric so that a runtime can tell
# it is not root.
USER 33:33
EXPOSE 8080 50051
# SIGQUIT: finish the requests in flight, then exit (SIGTERM would cut them).
STOPSIGNAL SIGQUIT
# -e stderr: the error log before nginx.conf is read (the built-in
# /var/log/nginx path is not writable here).
CMD ["nginx", "-e", "stderr", "-g", "daemon off;"]
