# The salam binary in a small image: `salam serve` by default, any subcommand otherwise.
# Build from the repository root: docker build -f docker/Dockerfile -t salam .
FROM rust:1-bookworm AS build
WORKDIR /src
COPY . .
RUN cargo build --release -p salam

FROM debian:bookworm-slim
COPY --from=build /src/target/release/salam /usr/local/bin/salam
COPY --from=build /src/data/sample /opt/salam/sample
EXPOSE 8080
ENTRYPOINT ["salam"]
CMD ["serve", "--addr", "0.0.0.0:8080"]
