//! Cost of the relay's fan-out core: one packet into a room of N viewers
//! (queueing only, no sockets), and the late-join replay.

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use fap::packet::{FramePacket, Packet, Start};
use server::control::ParticipantInfo;
use server::metrics::Metrics;
use server::room::{MemberHandle, Room};
use server::{Limits, Role};
use std::time::Instant;
use tokio::sync::mpsc;

fn frame(seq: u32) -> Packet {
    let start = if seq.is_multiple_of(50) { Start::Intra(seq) } else { Start::After(0) };
    Packet::Frame(FramePacket {
        seq: (seq % 32) as u8,
        start,
        face_lost: false,
        count: 1,
        payload: vec![7; 16],
    })
}

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("fanout");
    for n in [100usize, 2000] {
        let (room, limits, m) = (Room::new("b"), Limits::default(), Metrics::default());
        let (mt, _mr) = mpsc::channel(8);
        let (ct, _cr) = mpsc::channel(8);
        let publisher = ParticipantInfo { id: 1, name: "p".into(), role: Role::Publish };
        room.join(publisher, MemberHandle { media: mt, ctrl: ct }, Instant::now(), &m);
        let mut rx = Vec::new();
        for id in 0..n {
            let (mt, mr) = mpsc::channel(256);
            let (ct, cr) = mpsc::channel(64);
            let info = ParticipantInfo { id: id as u32 + 2, name: String::new(), role: Role::View };
            room.join(info, MemberHandle { media: mt, ctrl: ct }, Instant::now(), &m);
            rx.push((mr, cr));
        }
        let h = client::loadgen::header();
        room.publish(1, &h, &h.encode(), Instant::now(), &limits, &m).unwrap();
        let mut seq = 0;
        g.throughput(Throughput::Elements(n as u64));
        g.bench_function(BenchmarkId::new("publish_to_viewers", n), |b| {
            b.iter(|| {
                let p = frame(seq);
                seq += 1;
                room.publish(1, &p, &p.encode(), Instant::now(), &limits, &m).unwrap();
                // Drain like the writers would, so queues never fill.
                for (mr, _) in rx.iter_mut() {
                    while mr.try_recv().is_ok() {}
                }
            })
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
