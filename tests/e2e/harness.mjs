// Why: every browser test needs the same three things — the release server on a free port with a
// temporary database, Debian's chromium driven by playwright-core (never a downloaded browser,
// a fresh profile each time, no network), and screenshots at the two sizes the dashboard must
// work at — so they live here once.

import { spawn } from 'node:child_process';
import { mkdtempSync, mkdirSync, rmSync } from 'node:fs';
import net from 'node:net';
import os from 'node:os';
import path from 'node:path';
import { chromium } from 'playwright-core';

export const BIN = process.env.MLC_BIN || path.resolve(import.meta.dirname, '../../target/release/mlc');
export const OUT = process.env.MLC_E2E_OUT || path.resolve(import.meta.dirname, 'test-results');
const TMP = process.env.MLC_E2E_TMP || os.tmpdir();
mkdirSync(OUT, { recursive: true });

function freePort() {
  return new Promise((resolve, reject) => {
    const s = net.createServer();
    s.once('error', reject);
    s.listen(0, '127.0.0.1', () => { const { port } = s.address(); s.close(() => resolve(port)); });
  });
}

/** Starts `mlc serve` on 127.0.0.1:free-port; returns {url, port, db, stop(), log()}. */
export async function startServer({ db, token, args = [] } = {}) {
  const dir = mkdtempSync(path.join(TMP, 'mlc-e2e-'));
  const dbPath = db || path.join(dir, 'e2e.db');
  const port = await freePort();
  const argv = ['serve', '--addr', `127.0.0.1:${port}`, '--db', dbPath, ...(token ? ['--token', token] : []), ...args];
  const child = spawn(BIN, argv, { stdio: ['ignore', 'pipe', 'pipe'], env: { ...process.env, RUST_LOG: process.env.RUST_LOG || 'warn' } });
  let log = '';
  child.stdout.on('data', (d) => { log += d; });
  child.stderr.on('data', (d) => { log += d; });
  const url = `http://127.0.0.1:${port}`;
  const deadline = Date.now() + 30000;
  for (;;) {
    if (child.exitCode !== null) throw new Error(`mlc serve exited (${child.exitCode}):\n${log}`);
    try { const r = await fetch(`${url}/healthz`); if (r.ok) break; } catch { /* not yet */ }
    if (Date.now() > deadline) { child.kill('SIGKILL'); throw new Error(`mlc serve did not answer /healthz:\n${log}`); }
    await new Promise((r) => setTimeout(r, 100));
  }
  return {
    url, port, db: dbPath,
    log: () => log,
    async api(p, { method = 'GET', body } = {}) {
      const headers = { 'Content-Type': 'application/json' };
      if (token) headers.Authorization = `Bearer ${token}`;
      const r = await fetch(`${url}/api/v1${p}`, { method, headers, body: body === undefined ? undefined : JSON.stringify(body) });
      const text = await r.text();
      return { status: r.status, json: text ? JSON.parse(text) : null };
    },
    /** A preset's config with `set` ({path: value}) applied, as the form would send it. */
    async presetConfig(name, set = {}) {
      const presets = (await this.api('/presets')).json;
      const p = presets.find((x) => x.name === name);
      if (!p) throw new Error(`no preset ${name}`);
      const cfg = structuredClone(p.config);
      for (const [k, v] of Object.entries(set)) {
        const keys = k.split('.');
        let o = cfg;
        for (const key of keys.slice(0, -1)) o = o[key];
        o[keys.at(-1)] = v;
      }
      return cfg;
    },
    async stop() {
      if (child.exitCode === null) {
        child.kill('SIGTERM');
        await Promise.race([new Promise((r) => child.once('exit', r)), new Promise((r) => setTimeout(r, 8000))]);
        if (child.exitCode === null) child.kill('SIGKILL');
      }
      if (!db) rmSync(dir, { recursive: true, force: true });
    },
  };
}

/** Debian's chromium with a fresh profile; returns {context, page, close()}. */
export async function browser({ width = 1280, height = 800 } = {}) {
  const profile = mkdtempSync(path.join(TMP, 'mlc-chromium-'));
  const context = await chromium.launchPersistentContext(profile, {
    executablePath: '/usr/bin/chromium',
    headless: true,
    viewport: { width, height },
    args: ['--headless', '--no-sandbox', '--disable-gpu', '--disable-background-networking', '--disable-component-update',
      '--disable-sync', '--no-first-run', '--disable-default-apps', '--disable-extensions'],
  });
  const page = context.pages()[0] || await context.newPage();
  const errors = [];
  page.on('pageerror', (e) => errors.push(String(e)));
  page.on('console', (m) => { if (m.type() === 'error') errors.push(m.text()); });
  return {
    context, page, errors,
    async close() { await context.close(); rmSync(profile, { recursive: true, force: true }); },
  };
}

/** Screenshots of the current page at 1280x800 and 400 px wide: OUT/<name>-1280.png, -400.png. */
export async function screenshots(page, name, { settle = 400 } = {}) {
  const files = [];
  for (const [w, hgt] of [[1280, 800], [400, 800]]) {
    await page.setViewportSize({ width: w, height: hgt });
    await page.waitForTimeout(settle);
    const file = path.join(OUT, `${name}-${w}.png`);
    await page.screenshot({ path: file, fullPage: w === 400 ? false : false });
    files.push(file);
  }
  await page.setViewportSize({ width: 1280, height: 800 });
  return files;
}

/** Polls fn() until it returns a truthy value (or throws after `timeout` ms). */
export async function until(fn, { timeout = 60000, every = 200, what = 'condition' } = {}) {
  const t0 = Date.now();
  let last;
  for (;;) {
    try { last = await fn(); if (last) return last; } catch (e) { last = e; }
    if (Date.now() - t0 > timeout) throw new Error(`timed out waiting for ${what} (last: ${last})`);
    await new Promise((r) => setTimeout(r, every));
  }
}
