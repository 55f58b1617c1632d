// Test helpers for the browser tests: Debian's Chromium driven by
// playwright-core, why the tests cannot run here (or ''), where their
// screenshots go, and a polling wait.
import { existsSync } from 'node:fs';
import { join } from 'node:path';
import { salamBin, ROOT } from './salam.js';

export const CHROMIUM = '/usr/bin/chromium';
let playwright = null;
try {
  playwright = await import('playwright-core');
} catch {
  playwright = null;
}

/** Why the browser tests cannot run, or '' (under CI a reason is a failure). */
export const why = !salamBin() ? 'no salam binary' : !existsSync(CHROMIUM) ? 'no /usr/bin/chromium (apt-get install chromium)'
  : !playwright ? 'no playwright-core (npm ci in web/)' : '';

/** Screenshots and measurements: $SALAM_WEB_OUT, default target/web-test. */
export const OUT = process.env.SALAM_WEB_OUT || join(ROOT, 'target/web-test');

export const sleep = (ms) => new Promise((r) => setTimeout(r, ms));

/** Polls `fn` every 100 ms until it returns something truthy; throws after `ms`. */
export async function waitFor(fn, ms, what) {
  const t0 = Date.now();
  for (;;) {
    const v = await fn();
    if (v) return v;
    if (Date.now() - t0 > ms) throw new Error(`timed out after ${ms} ms waiting for ${what}`);
    await sleep(100);
  }
}

/** Headless Chromium with its profile in `userDataDir`, 720×640 (`extra`: more context options). */
export function launch(userDataDir, extra = {}) {
  return playwright.chromium.launchPersistentContext(userDataDir, {
    ...extra,
    executablePath: CHROMIUM,
    headless: true,
    viewport: extra.viewport ?? { width: 720, height: 640 },
    args: ['--headless', '--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run',
      '--disable-background-networking', '--disable-component-update', '--disable-sync'],
    // (headless Chromium gives WebGL2 through SwiftShader with these flags alone)
  });
}
