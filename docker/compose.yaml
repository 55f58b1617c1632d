# A relay and a publisher replaying the bundled sample into room "demo".
# docker compose -f docker/compose.yaml up   (then: salam view --server ws://127.0.0.1:8080 --room demo)
# The relay refuses to run open on a non-loopback address: set SALAM_SECRET and mint tokens with `salam token`.
services:
  server:
    build: { context: .., dockerfile: docker/Dockerfile }
    environment: [SALAM_SECRET]
    ports: ["8080:8080"]
  sender:
    build: { context: .., dockerfile: docker/Dockerfile }
    depends_on: [server]
    environment: [SALAM_TOKEN]
    entrypoint: ["sh", "-c", "salam send /opt/salam/sample/speech_salam --server ws://server:8080 --room demo --token \"$$SALAM_TOKEN\" --realtime"]
