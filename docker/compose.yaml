# NATS, two relay nodes sharing its rooms, and a publisher replaying the bundled sample into room "demo" on node a.
#   export SALAM_SECRET=$(head -c 32 /dev/urandom | base64)
#   export SALAM_TOKEN=$(salam token --room demo --role publish --ttl 24h)
#   docker compose -f docker/compose.yaml up
#   salam view --server ws://127.0.0.1:8081 --room demo --token "$(salam token --room demo --role view --ttl 1h)"   # node b
# The relays refuse to run open on a non-loopback address: SALAM_SECRET is required.
services:
  nats:
    image: nats:2
  relay-a:
    build: { context: .., dockerfile: docker/Dockerfile }
    command: ["serve", "--addr", "0.0.0.0:8080", "--nats", "nats://nats:4222"]
    environment: [SALAM_SECRET]
    depends_on: [nats]
    ports: ["8080:8080"]
  relay-b:
    build: { context: .., dockerfile: docker/Dockerfile }
    command: ["serve", "--addr", "0.0.0.0:8080", "--nats", "nats://nats:4222"]
    environment: [SALAM_SECRET]
    depends_on: [nats]
    ports: ["8081:8080"]
  sender:
    build: { context: .., dockerfile: docker/Dockerfile }
    depends_on:
      relay-a: { condition: service_healthy }
    environment: [SALAM_TOKEN]
    # Replays the sample in real time, again after each run.
    restart: unless-stopped
    entrypoint: ["sh", "-c", "exec salam send /opt/salam/sample/speech_salam --server ws://relay-a:8080 --room demo --token \"$$SALAM_TOKEN\" --realtime"]
