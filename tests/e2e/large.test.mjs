// Why: the dashboard must stay fast where others slow down: a campaign of 100 000 evaluations
// (written by the fixture through the store, see tests/e2e_browser.rs) loads on the live page and
// its table scrolls end to end. The time to first render is printed, not asserted (the machine
// is shared and noisy).

import { after, before, test } from 'node:test';
import assert from 'node:assert/strict';
import { browser, screenshots, startServer, until } from './harness.mjs';

const DB = process.env.MLC_E2E_FIXTURE_DB;
const ID = process.env.MLC_E2E_FIXTURE_ID || '1';
let srv; let b;
before(async () => { if (DB) { srv = await startServer({ db: DB }); b = await browser(); } });
after(async () => { await b?.close(); await srv?.stop(); });

test('a 100 000-evaluation campaign loads and its table scrolls', { skip: DB ? false : 'MLC_E2E_FIXTURE_DB not set (run through cargo test --test e2e_browser)' }, async () => {
  const page = b.page;
  const t0 = Date.now();
  await page.goto(`${srv.url}/campaigns/${ID}`);
  await page.waitForSelector('#view[data-first-render-ms]', { timeout: 120000 });
  const wall = Date.now() - t0;
  const inPage = Number(await page.getAttribute('#view', 'data-first-render-ms'));
  const points = Number(await page.getAttribute('#learning-plot', 'data-total-points'));
  console.log(`TIME TO FIRST RENDER at ${points} evaluations: ${wall} ms from navigation (${inPage} ms in the page from module start to plot drawn)`);
  assert.ok(points >= 100000, `the series has every evaluation (${points})`);
  await screenshots(page, 'large-learning');
  // The first generation: 60 000 individuals in one table.
  await page.goto(`${srv.url}/campaigns/${ID}?tab=generations&g=1`);
  await page.waitForSelector('.vt-row[data-index="0"] div.n', { timeout: 60000 });
  const total = await page.$eval('.vt', () => Number(document.querySelector('.vt .muted').textContent.replace(/\D/g, '')));
  console.log(`TABLE of generation 1: ${total} rows`);
  assert.ok(total >= 50000, `a generation of ${total} rows`);
  // Scroll to the end in 40 steps, timing each frame.
  const frames = await page.$eval('.vt-body', async (body) => {
    const times = [];
    for (let i = 1; i <= 40; i++) {
      const t = performance.now();
      body.scrollTop = (body.scrollHeight * i) / 40;
      await new Promise((r) => requestAnimationFrame(() => requestAnimationFrame(r)));
      times.push(performance.now() - t);
    }
    return times;
  });
  const tEnd = Date.now();
  await until(async () => (await page.$(`.vt-row[data-index="${total - 1}"] div.n`)) !== null, { timeout: 90000, what: 'the last row rendered' });
  console.log(`LAST ROW of ${total} filled ${Date.now() - tEnd} ms after the scroll stopped (one page fetched from the server)`);
  frames.sort((a, c) => a - c);
  console.log(`TABLE SCROLL over ${total} rows: median frame ${frames[20].toFixed(1)} ms, worst ${frames.at(-1).toFixed(1)} ms (40 jumps)`);
  await screenshots(page, 'large-table');
});
