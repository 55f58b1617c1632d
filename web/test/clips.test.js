// Every clip (the bundled sample and ../shared/data): `salam encode` → .salam,
// decoded here equals `salam decode` within 1e-3 px on every frame; and the
// JS face model poses the same mesh as crates/receiver (`salam mesh`) within
// 0.01 px on sampled frames and adversarial FCP sets.
import { test } from 'node:test';
import assert from 'node:assert/strict';
import { readFileSync } from 'node:fs';
import { join } from 'node:path';
import { readContainer } from '../envelope.js';
import { decodePackets } from '../codec.js';
import { FaceModel } from '../model.js';
import { salam, clips, missing, tmp } from './salam.js';

const why = missing();
if (why) {
  if (process.env.CI) test('clip conformance prerequisites', () => assert.fail(why));
  else test(`clip conformance (skipped: ${why})`, { skip: why }, () => {});
}

const list = why ? [] : clips();
if (!why && process.env.CI) test('the shared clips are all there', () => assert.ok(list.length >= 14, `${list.length} clips`));

for (const [name, dir] of list) {
  test(`clip ${name}`, () => {
    const d = tmp();
    const file = join(d, 'clip.salam');
    salam('encode', dir, '--out', file);
    salam('decode', file, '--out', join(d, 'decoded.json'));
    const want = JSON.parse(readFileSync(join(d, 'decoded.json'), 'utf8'));
    const packets = readContainer(new Uint8Array(readFileSync(file)));
    const { header, frames } = decodePackets(packets);
    assert.equal(frames.length, want.frames.length, 'frame count');
    let worst = 0;
    frames.forEach((f, i) => {
      for (let j = 0; j < 29; j++) {
        const w = want.frames[i][String(j + 1)];
        worst = Math.max(worst, Math.abs(f.fcps[j][0] - w[0]), Math.abs(f.fcps[j][1] - w[1]));
      }
    });
    assert.ok(worst <= 1e-3, `${name}: FCPs differ by ${worst} px`);

    salam('mesh', file, '--out', join(d, 'mesh.json'), '--every', '10');
    const mesh = JSON.parse(readFileSync(join(d, 'mesh.json'), 'utf8'));
    const model = new FaceModel(mesh.neutral_fcps, mesh.width, mesh.height, mesh.mirrored);
    assert.equal(header.width, mesh.width);
    assert.equal(model.neutralMesh.vertices.length, mesh.neutral_vertices.length, 'vertex count');
    assert.equal(model.triangles.length, mesh.triangles.length, 'triangle count');
    assert.deepEqual(model.triangles, mesh.triangles, 'triangles');
    let meshWorst = 0;
    let where = '';
    for (const c of mesh.cases) {
      const got = model.pose(c.fcps);
      c.vertices.forEach((v, k) => {
        const e = Math.max(Math.abs(got.vertices[k][0] - v[0]), Math.abs(got.vertices[k][1] - v[1]));
        if (e > meshWorst) {
          meshWorst = e;
          where = `${c.name} vertex ${k} (${model.labels[k]})`;
        }
      });
      c.irises.forEach((ir, k) => {
        const e = Math.max(Math.abs(got.irises[k].centre[0] - ir.centre[0]), Math.abs(got.irises[k].centre[1] - ir.centre[1]), Math.abs(got.irises[k].radius - ir.radius));
        if (e > meshWorst) {
          meshWorst = e;
          where = `${c.name} iris ${k}`;
        }
      });
    }
    assert.ok(meshWorst <= 0.01, `${name}: mesh differs by ${meshWorst} px at ${where}`);
    assert.ok(mesh.cases.some((c) => !c.sane), 'the adversarial sets reach the fold guard');
  });
}
