#!/usr/bin/env node
/**
 * Reference outputs of a TF.js graph model, computed by TF.js itself (pure-JS CPU backend, no tfjs-node).
 *
 *   node reference.js JOB.json
 *
 * JOB.json (written by make_fixtures.py):
 *   {"model": "/path/centernet.json",
 *    "outputs": ["tower_0/detections", ...],
 *    "inputs": [{"name": "render", "file": "render.f32", "shape": [1, 512, 512, 3],
 *                "resize": [512, 512] (optional: tf.image.resizeBilinear first, default args, as human does)}],
 *    "resizes": [{"name": "r1", "file": "small.f32", "shape": [1, h, w, 3], "size": [oh, ow],
 *                 "alignCorners": false, "halfPixelCenters": false}],
 *    "out_dir": "/tmp/out"}
 * Input files are raw little-endian float32 in NHWC order. For every input and output it writes
 * OUT_DIR/<name>.<output with '/' -> '_'>.f32 (raw float32) and, for every resize, OUT_DIR/<name>.f32;
 * OUT_DIR/shapes.json lists the shapes.
 */
'use strict';

const fs = require('fs');
const path = require('path');
const tf = require('@tensorflow/tfjs');

function readF32(file) {
  const buf = fs.readFileSync(file);
  const copy = new ArrayBuffer(buf.byteLength); // a fresh, 4-byte aligned buffer
  new Uint8Array(copy).set(buf);
  return new Float32Array(copy);
}

function writeF32(file, values) {
  const f32 = values instanceof Float32Array ? values : Float32Array.from(values);
  fs.writeFileSync(file, Buffer.from(f32.buffer, f32.byteOffset, f32.byteLength));
}

/** An IOHandler reading model.json and its shards from disk (what loadGraphModel gets over HTTP in a browser). */
function fileHandler(jsonPath) {
  return {
    load: async () => {
      const json = JSON.parse(fs.readFileSync(jsonPath, 'utf8'));
      const weightSpecs = [];
      const shards = [];
      for (const group of json.weightsManifest) {
        weightSpecs.push(...group.weights);
        for (const p of group.paths) shards.push(fs.readFileSync(path.join(path.dirname(jsonPath), p)));
      }
      const all = Buffer.concat(shards);
      const weightData = all.buffer.slice(all.byteOffset, all.byteOffset + all.byteLength);
      return {
        modelTopology: json.modelTopology,
        weightSpecs,
        weightData,
        format: json.format,
        generatedBy: json.generatedBy,
        convertedBy: json.convertedBy,
        signature: json.signature,
        userDefinedMetadata: json.userDefinedMetadata,
      };
    },
  };
}

async function main() {
  const jobFile = process.argv[2];
  if (!jobFile) {
    console.error('usage: node reference.js JOB.json');
    process.exit(2);
  }
  const job = JSON.parse(fs.readFileSync(jobFile, 'utf8'));
  await tf.setBackend('cpu');
  await tf.ready();
  fs.mkdirSync(job.out_dir, { recursive: true });
  const shapes = { tfjs: tf.version.tfjs, backend: tf.getBackend() };

  for (const r of job.resizes || []) {
    const x = tf.tensor(readF32(r.file), r.shape, 'float32');
    const y = tf.image.resizeBilinear(x, r.size, !!r.alignCorners, !!r.halfPixelCenters);
    writeF32(path.join(job.out_dir, `${r.name}.f32`), await y.data());
    shapes[r.name] = y.shape;
    tf.dispose([x, y]);
  }

  if ((job.inputs || []).length) {
    const model = await tf.loadGraphModel(fileHandler(job.model));
    for (const inp of job.inputs) {
      const t0 = Date.now();
      let x = tf.tensor(readF32(inp.file), inp.shape, 'float32');
      if (inp.resize) {
        const resized = tf.image.resizeBilinear(x, inp.resize);
        tf.dispose(x);
        x = resized;
      }
      let outs = model.execute(x, job.outputs);
      if (!Array.isArray(outs)) outs = [outs];
      for (let i = 0; i < job.outputs.length; i++) {
        const key = `${inp.name}.${job.outputs[i].replace(/\//g, '_')}`;
        writeF32(path.join(job.out_dir, `${key}.f32`), await outs[i].data());
        shapes[key] = outs[i].shape;
      }
      tf.dispose([x, ...outs]);
      console.log(`${inp.name}: ${Date.now() - t0} ms`);
    }
  }
  fs.writeFileSync(path.join(job.out_dir, 'shapes.json'), JSON.stringify(shapes, null, 1));
}

main().catch((err) => {
  console.error(err && err.stack ? err.stack : String(err));
  process.exit(1);
});
