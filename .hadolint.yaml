# hadolint (scripts/lint-deploy.sh runs it on every Dockerfile under docker/).
# Every finding fails the lint; each rule ignored here says why.
failure-threshold: info
ignored:
  # DL3008 "pin versions in apt-get install": Debian's security archive keeps
  # only the newest version of a package, so a pinned version stops
  # installing once a security update lands; the images take what bookworm
  # serves at build time, and the base image tag fixes the release.
  - DL3008
  # DL3059 "multiple consecutive RUN": only in docker/Dockerfile's build
  # stage (cargo build, then scripts/setup-ort.sh), whose layers are not
  # shipped in the runtime image; separate steps say which one failed.
  - DL3059
  # DL3025 "JSON notation for CMD": fires on docker/Dockerfile's
  # `HEALTHCHECK CMD curl ... || exit 1`, which needs the shell form: the
  # `|| exit 1` maps curl's exit codes to 1, the one Docker documents as
  # unhealthy. ENTRYPOINT and CMD lines use JSON notation.
  - DL3025
