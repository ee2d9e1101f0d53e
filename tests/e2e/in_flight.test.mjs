// Why: a campaign whose evaluations are the user's slow program (plant "command") must show on
// its page where they are — queued for a thread, running on this machine — and the badges must
// go away when the campaign is done. The program here sleeps, so the states last long enough to
// be seen; the page is photographed while they show.

import { after, before, test } from 'node:test';
import assert from 'node:assert/strict';
import { chmodSync, mkdtempSync, rmSync, writeFileSync } from 'node:fs';
import os from 'node:os';
import path from 'node:path';
import { browser, screenshots, startServer, until } from './harness.mjs';

let srv; let b; let page; let work;

before(async () => {
  srv = await startServer();
  b = await browser();
  page = b.page;
  work = mkdtempSync(path.join(process.env.MLC_E2E_TMP || os.tmpdir(), 'mlc-e2e-plant-'));
});
after(async () => { await b?.close(); await srv?.stop(); if (work) rmSync(work, { recursive: true, force: true }); });

test('evaluations of a slow command plant show as queued and running, then go away', async () => {
  const program = path.join(work, 'slow-plant.sh');
  writeFileSync(program, '#!/bin/sh\nsleep 1.5\necho \'{"cost": 0.5}\' > "$MLC_RESULT"\n');
  chmodSync(program, 0o755);
  const cfg = await srv.presetConfig('gmfm');
  cfg.name = 'e2e in flight';
  cfg.plant = 'command';
  cfg.goal = 'plant_cost';
  cfg.t = 20 * 2 * Math.PI / 200;
  cfg.parallelism = 2;
  cfg.trace_seconds = 0;
  cfg.references = { ...cfg.references, open_loop: 'none' };
  cfg.gp.generations = 1;
  cfg.gp.population = { first: 8, rest: 8 };
  cfg.final_statistics = { ...cfg.final_statistics, candidates: 0 };
  cfg.command = { program, sensors: 4, dt: 2 * Math.PI / 200, timeout_s: 30, work_dir: work };
  const res = await srv.api('/campaigns', { method: 'POST', body: cfg });
  assert.equal(res.status, 201, JSON.stringify(res.json));
  const id = res.json.id;
  await page.goto(`${srv.url}/campaigns/${id}`);

  const count = (sel) => page.$eval(sel, (e) => Number(e.dataset.count)).catch(() => 0);
  let shot = false; let maxQueued = 0; let maxRunning = 0; let node = '';
  await until(async () => {
    if (await page.isVisible('#in-flight')) {
      const q = await count('#in-flight .flight.queued');
      const r = await count('#in-flight .flight.running');
      maxQueued = Math.max(maxQueued, q);
      maxRunning = Math.max(maxRunning, r);
      if (r > 0) node = await page.getAttribute('#in-flight .flight.running', 'title');
      if (q > 0 && r > 0 && !shot) { await screenshots(page, 'campaign-in-flight', { settle: 100 }); shot = true; }
    }
    return shot;
  }, { timeout: 120000, every: 100, what: 'queued and running badges at once' });
  assert.ok(maxRunning >= 1 && maxRunning <= 2, `at most the two threads run (${maxRunning})`);
  assert.ok(maxQueued >= 1, 'some evaluations wait for a thread');
  // The title lists the nodes with their counts ("vm ×2").
  assert.ok(node.startsWith(os.hostname()), `running on this machine (${node})`);

  await until(async () => (await page.textContent('#campaign-status').catch(() => '')) === 'finished', { timeout: 180000, what: 'status finished' });
  await until(async () => !(await page.isVisible('#in-flight')), { timeout: 10000, what: 'the badges go away' });
  const detail = (await srv.api(`/campaigns/${id}`)).json;
  assert.ok(!detail.in_flight || (!detail.in_flight.queued && !detail.in_flight.running), JSON.stringify(detail.in_flight));
  await screenshots(page, 'campaign-in-flight-done');
  // A finished command campaign has no figures to fetch (404s); anything else is a bug.
  assert.deepEqual(b.errors.filter((e) => !/status of 404/.test(e)), [], 'no errors in the page');
});
