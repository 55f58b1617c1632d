// Runs face-api.js's 68-point landmark net (SSD MobileNet v1 face box, then
// the landmark CNN; MIT, weights from @vladmandic/face-api's model/ folder)
// on raw 8-bit gray frames, on tfjs's pure-JS CPU backend. Driven by
// bench/public_landmarker.py, which writes the frames and scores the points.
//
//   node public_landmarker.mjs NODE_MODULES INDEX.json OUT.json
import { createRequire } from 'module';
import fs from 'fs';
const [modules, indexPath, outPath] = process.argv.slice(2);
const require = createRequire(`${modules}/`);
const faceapi = require('face-api.js');
const tf = faceapi.tf;
await tf.setBackend('cpu');
await tf.ready();
const weights = `${modules}/@vladmandic/face-api/model`;
function load(net, name) {
  const manifest = JSON.parse(fs.readFileSync(`${weights}/${name}-weights_manifest.json`));
  const bin = fs.readFileSync(`${weights}/${name}.bin`);
  const buf = bin.buffer.slice(bin.byteOffset, bin.byteOffset + bin.byteLength);
  net.loadFromWeightMap(tf.io.decodeWeights(buf, manifest.flatMap((g) => g.weights)));
}
load(faceapi.nets.ssdMobilenetv1, 'ssd_mobilenetv1_model');
load(faceapi.nets.faceLandmark68Net, 'face_landmark_68_model');
const index = JSON.parse(fs.readFileSync(indexPath));
const out = {};
for (const [clip, frames] of Object.entries(index)) {
  out[clip] = {};
  for (const { frame, width, height, raw } of frames) {
    const gray = fs.readFileSync(raw);
    const rgb = new Int32Array(width * height * 3);
    for (let i = 0; i < width * height; i++) rgb[3 * i] = rgb[3 * i + 1] = rgb[3 * i + 2] = gray[i];
    const img = tf.tensor3d(rgb, [height, width, 3], 'int32');
    const det = await faceapi
      .detectSingleFace(img, new faceapi.SsdMobilenetv1Options({ minConfidence: 0.3 }))
      .withFaceLandmarks();
    img.dispose();
    out[clip][frame] = det ? det.landmarks.positions.map((p) => [p.x, p.y]) : null;
  }
  console.error(`${clip}: ${frames.length} frame(s)`);
}
fs.writeFileSync(outPath, JSON.stringify(out));
