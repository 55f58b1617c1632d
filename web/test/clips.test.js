// Every clip (the bundled sample and ../shared/data): `salam encode` → .salam,
// decoded here equals `salam decode` within 1e-3 px on every frame; and the
// JS face model poses the same mesh as crates/receiver (`salam mesh`) within
// 0.01 px on sampled frames and adversarial FCP sets.
import { test } from 'node:test';
import assert from 'node:assert/strict';
import { readFileSync, rmSync } from 'node:fs';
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
  test(`clip ${name}`, (t) => {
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
    t.diagnostic(`${frames.length} frames, worst FCP difference ${worst.toExponential(2)} px`);

    for (const mirrored of [false, true]) {
      const out = join(d, `mesh-${mirrored}.json`);
      salam('mesh', file, '--out', out, '--every', '10', ...(mirrored ? ['--mirrored'] : []));
      const mesh = JSON.parse(readFileSync(out, 'utf8'));
      const model = new FaceModel(mesh.neutral_fcps, mesh.width, mesh.height, mesh.mirrored);
      assert.equal(header.width, mesh.width);
      assert.equal(model.neutralMesh.vertices.length, mesh.neutral_vertices.length, 'vertex count');
      assert.deepEqual(model.triangles, mesh.triangles, 'triangles');
      let meshWorst = 0;
      let where = '';
      const check = (e, what) => {
        if (e > meshWorst) {
          meshWorst = e;
          where = what;
        }
      };
      for (const c of mesh.cases) {
        const got = model.pose(c.fcps);
        c.vertices.forEach((v, k) => check(Math.max(Math.abs(got.vertices[k][0] - v[0]), Math.abs(got.vertices[k][1] - v[1])), `${c.name} vertex ${k} (${model.labels[k]})`));
        c.irises.forEach((ir, k) => check(Math.max(Math.abs(got.irises[k].centre[0] - ir.centre[0]), Math.abs(got.irises[k].centre[1] - ir.centre[1]), Math.abs(got.irises[k].radius - ir.radius)), `${c.name} iris ${k}`));
      }
      const insane = mesh.cases.filter((c) => !c.sane).length;
      assert.ok(meshWorst <= 0.01, `${name}: mesh differs by ${meshWorst} px at ${where}`);
      assert.ok(insane > 0, 'the adversarial sets reach the fold guard');
      t.diagnostic(`${mirrored ? 'mirrored' : 'independent'}: ${mesh.cases.length} meshes (${insane} need the fold guard), worst vertex difference ${meshWorst.toExponential(2)} px`);
    }
    rmSync(d, { recursive: true, force: true });
  });
}
