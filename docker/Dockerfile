# The salam binary in a small image: `salam serve` by default, any subcommand otherwise.
# Build from the repository root (the build context; .dockerignore keeps target/ and .git out):
#   docker build -f docker/Dockerfile -t salam .
FROM rust:1-bookworm AS build
WORKDIR /src
COPY . .
RUN cargo build --release --locked -p salam

FROM debian:bookworm-slim
RUN useradd --system --uid 10001 --no-create-home --shell /usr/sbin/nologin salam
COPY --from=build /src/target/release/salam /usr/local/bin/salam
COPY data/sample /opt/salam/sample
USER salam
EXPOSE 8080
# No curl in the slim image: bash's /dev/tcp speaks enough HTTP. /healthz answers
# "ok" (plus the NATS state on a cluster node) whenever the relay serves.
HEALTHCHECK --interval=10s --timeout=3s --start-period=5s --retries=3 \
  CMD ["bash", "-c", "exec 3<>/dev/tcp/127.0.0.1/8080 && printf 'GET /healthz HTTP/1.0\\r\\n\\r\\n' >&3 && grep -q '^ok' <&3"]
ENTRYPOINT ["salam"]
CMD ["serve", "--addr", "0.0.0.0:8080"]
