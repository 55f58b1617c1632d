// Test helpers: the `salam` binary (SALAM_BIN, else target/release or
// target/debug of this checkout) and the clips the conformance runs on.
import { existsSync, readdirSync, mkdtempSync } from 'node:fs';
import { execFileSync } from 'node:child_process';
import { tmpdir } from 'node:os';
import { join } from 'node:path';
import { fileURLToPath } from 'node:url';

export const ROOT = fileURLToPath(new URL('../../', import.meta.url));

/** Path of the salam binary, or null (tests then skip, or fail under CI). */
export function salamBin() {
  const cands = [process.env.SALAM_BIN, join(ROOT, 'target/debug/salam'), join(ROOT, 'target/release/salam')];
  return cands.find((p) => p && existsSync(p)) ?? null;
}

/** Runs salam with arguments; throws with its stderr on failure. */
export function salam(...args) {
  const bin = salamBin();
  return execFileSync(bin, args, { encoding: 'utf8', stdio: ['ignore', 'pipe', 'pipe'] });
}

/** The bundled sample and every clip under ../shared/data (when present). */
export function clips() {
  const out = [['sample/speech_salam', join(ROOT, 'data/sample/speech_salam')]];
  const shared = join(ROOT, '../shared/data');
  for (const kind of ['synth', 'real']) {
    const d = join(shared, kind);
    if (!existsSync(d)) continue;
    for (const c of readdirSync(d).sort()) {
      if (existsSync(join(d, c, 'fcp_init.json'))) out.push([`${kind}/${c}`, join(d, c)]);
    }
  }
  return out;
}

/** Why shared-data tests cannot run, or '' (CI makes a missing part a failure). */
export function missing() {
  if (!salamBin()) return 'no salam binary (cargo build -p salam, or set SALAM_BIN)';
  if (!existsSync(join(ROOT, '../shared/data'))) return '../shared/data is missing';
  return '';
}

export const tmp = () => mkdtempSync(join(tmpdir(), 'salam-web-'));

export const CHROMIUM = '/usr/bin/chromium';

/** playwright-core (or null) and why the browser tests cannot run ('' when they can). */
export async function browserPrereqs() {
  let playwright = null;
  try {
    playwright = await import('playwright-core');
  } catch {
    playwright = null;
  }
  const why = !salamBin() ? 'no salam binary' : !existsSync(CHROMIUM) ? `no ${CHROMIUM} (apt-get install chromium)`
    : !playwright ? 'no playwright-core (npm ci in web/)' : '';
  return { playwright, why };
}
