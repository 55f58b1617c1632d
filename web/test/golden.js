// The golden-vector check both envelope formats share.
import assert from 'node:assert/strict';

/**
 * Decoded frames equal a vector's JSON frames: index and face-lost flag,
 * FAP integers exactly, FCPs within 1e-3 px (the JSON rounds to 1e-3, so the
 * f32 is within half of that plus float noise).
 */
export function assertFrames(frames, want) {
  assert.equal(frames.length, want.length, 'frame count');
  frames.forEach((f, i) => {
    const w = want[i];
    assert.equal(f.index, w.index);
    assert.equal(f.faceLost, w.face_lost, `frame ${i} face_lost`);
    const faps = {};
    for (let k = 1; k < 79; k++) if (f.faps[k] !== 0) faps[String(k)] = f.faps[k];
    assert.deepEqual(faps, w.faps, `frame ${i} FAPs`);
    f.fcps.forEach((p, j) => {
      for (let c = 0; c < 2; c++) {
        assert.ok(Math.abs(p[c] - w.fcps[j][c]) <= 1e-3, `frame ${i} FCP ${j + 1}: ${p[c]} vs ${w.fcps[j][c]}`);
      }
    });
  });
}
