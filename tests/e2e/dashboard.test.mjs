// Why: the dashboard's promises, checked in a real browser against the real server: a campaign
// started from the form runs to its end on the live page, the server's validation reaches the
// field, the zoom survives pushed generations, a reload catches up without duplicates or gaps, a
// deep link shows the same individual, and every page is photographed at 1280x800 and 400 px.

import { after, before, test } from 'node:test';
import assert from 'node:assert/strict';
import { browser, screenshots, startServer, until } from './harness.mjs';

const SMALL = 'maxw-ls-200-small';
// Slow enough (about 2 s a generation here) that generations arrive while the test looks.
const ZOOM_GENERATIONS = 8;
let srv; let b; let page; let finishedId = null;

before(async () => { srv = await startServer(); b = await browser(); page = b.page; });
after(async () => { await b?.close(); await srv?.stop(); });

const genCounter = async (p = page) => p.$eval('#gen-counter', (e) => [Number(e.dataset.generation), Number(e.dataset.generations)]).catch(() => [0, 0]);

test('a small preset with a changed field runs to its end on the live page', async () => {
  await page.goto(`${srv.url}/new`);
  await page.selectOption('#preset', SMALL);
  const gInput = page.locator('[data-path="gp.generations"]');
  await gInput.fill('4');
  await page.locator('[data-path="name"]').fill('e2e small');
  await screenshots(page, 'new-campaign');
  await page.click('button[type=submit]');
  await page.waitForURL(/\/campaigns\/\d+/);
  const id = Number(new URL(page.url()).pathname.split('/').pop());
  const detail = (await srv.api(`/campaigns/${id}`)).json;
  assert.equal(detail.config.gp.generations, 4, 'the changed field reached the server');
  await until(async () => { const [g, n] = await genCounter(); return n === 4 && g === 4; }, { timeout: 240000, what: 'generation 4 / 4' });
  await until(async () => (await page.textContent('#campaign-status')) === 'finished', { timeout: 60000, what: 'status finished' });
  await until(async () => (await page.getAttribute('#learning-plot', 'data-best-points')) === '4', { what: 'four best points' });
  const series = (await srv.api(`/campaigns/${id}/series`)).json;
  assert.equal(series.best.filter(Number.isFinite).length, 4, 'one best value per generation in the series');
  assert.ok(series.points.j.length >= 60 + 3 * 30, 'every evaluation is a point');
  await screenshots(page, 'campaign-learning');

  // The best law's text parses through the API.
  const lisp = (await page.textContent('#best-lisp')).trim();
  const parsed = await srv.api('/laws/parse', { method: 'POST', body: { lisp } });
  assert.equal(parsed.status, 200, `best law parses: ${lisp}`);

  finishedId = id;
  for (const tab of ['generations', 'statistics']) {
    await page.click(`#tab-${tab}`);
    await page.waitForTimeout(600);
    await screenshots(page, `campaign-${tab}`);
  }
  assert.deepEqual(b.errors.filter((e) => !/status of 404/.test(e)), [], 'no errors in the page');
});

test('the flow tab shows three non-uniform pseudo-visualisations', async () => {
  assert.ok(finishedId, 'the first test made a campaign');
  await page.goto(`${srv.url}/campaigns/${finishedId}?tab=flow`);
  await until(async () => (await page.$$('#pseudo-grid canvas.pv')).length === 3, { timeout: 60000, what: 'three pseudo-visualisations' });
  const spread = await page.$$eval('#pseudo-grid canvas.pv', (cs) => cs.map((c) => {
    const d = c.getContext('2d').getImageData(0, 12, c.width, c.height - 12).data;
    const seen = new Set();
    for (let i = 0; i < d.length; i += 4 * 13) seen.add(d[i]);
    return seen.size;
  }));
  for (const s of spread) assert.ok(s > 20, `pseudo-visualisation has many grey levels (${spread})`);
  await screenshots(page, 'campaign-flow');
});

test('evaluate a law: a parse error at its column, a run compared with the best', async () => {
  assert.ok(finishedId, 'the first test made a campaign');
  await page.goto(`${srv.url}/campaigns/${finishedId}?tab=evaluate`);
  await page.waitForSelector('#law-input');
  await until(async () => (await page.inputValue('#law-input')).length > 0, { what: 'the best law prefilled' });
  const lisp = await page.inputValue('#law-input');
  await screenshots(page, 'campaign-evaluate');
  // A parse error is shown at its column.
  await page.fill('#law-input', '(+ S0 (* 2 S1)');
  await until(async () => (await page.textContent('#law-error')).includes('column'), { what: 'a parse error with its column' });
  await page.fill('#law-input', lisp);
  await page.click('text=Run on this campaign’s plant');
  await until(async () => (await page.$('#law-compare')) !== null, { timeout: 60000, what: 'the law run' });
  await screenshots(page, 'campaign-evaluate-run');
});

test('a value out of range shows the server message at that field and starts nothing', async () => {
  const before = (await srv.api('/campaigns')).json.length;
  await page.goto(`${srv.url}/new?preset=${SMALL}`);
  await page.locator('[data-path="t"]').fill('100000');
  await page.click('button[type=submit]');
  const msg = page.locator('[data-field="t"] .field-error');
  await until(async () => (await msg.textContent()).length > 0, { what: 'a message at the field t' });
  const direct = await srv.api('/campaigns', { method: 'POST', body: await srv.presetConfig(SMALL, { t: 100000 }) });
  assert.equal(direct.status, 422);
  assert.equal(await msg.textContent(), direct.json.error.message, 'the server’s own message');
  assert.equal(await page.getAttribute('[data-path="t"]', 'aria-invalid'), 'true');
  assert.match(page.url(), /\/new/);
  assert.equal((await srv.api('/campaigns')).json.length, before, 'no campaign was created');
  await screenshots(page, 'new-campaign-error');
});

test('zoom is kept while generations arrive, and a reload catches up', async () => {
  const res = await srv.api('/campaigns', { method: 'POST', body: await srv.presetConfig(SMALL, { name: 'e2e zoom', 'gp.generations': ZOOM_GENERATIONS, 'gp.population': { first: 300, rest: 300 }, t: 8 }) });
  assert.equal(res.status, 201, JSON.stringify(res.json));
  const id = res.json.id;
  await page.goto(`${srv.url}/campaigns/${id}`);
  await until(async () => (await genCounter())[0] >= 1 && (await page.getAttribute('#learning-plot', 'data-generations')) !== '0', { timeout: 240000, what: 'a first generation' });
  const box = await page.locator('#learning-plot .u-over').boundingBox();
  await page.mouse.move(box.x + box.width * 0.05, box.y + box.height * 0.2);
  await page.mouse.down();
  await page.mouse.move(box.x + box.width * 0.5, box.y + box.height * 0.8, { steps: 8 });
  await page.mouse.up();
  await page.waitForTimeout(200);
  const scales = () => page.$eval('#learning-plot', (e) => [e.dataset.xmin, e.dataset.xmax, e.dataset.ymin, e.dataset.ymax].map(Number));
  const zoomed = await scales();
  const url = page.url();
  assert.match(url, /zx=/, 'the zoom is in the URL');
  const [g0] = await genCounter();
  assert.ok(g0 <= ZOOM_GENERATIONS - 2, `two generations are still to come (at ${g0})`);
  await until(async () => (await genCounter())[0] >= g0 + 2, { timeout: 240000, what: 'two more generations' });
  await until(async () => Number(await page.getAttribute('#learning-plot', 'data-generations')) >= g0 + 2, { what: 'the chart has the new generations' });
  assert.deepEqual(await scales(), zoomed, 'zoom unchanged');
  assert.equal(page.url(), url, 'URL unchanged');
  assert.ok(await page.isVisible('#new-badge'), 'an "N new" badge');
  await screenshots(page, 'campaign-zoomed');

  // Reload mid-campaign; then the generation table has every generation once.
  await page.reload();
  await page.waitForSelector('#learning-plot[data-xmin]');
  const back = await scales();
  back.forEach((v, i) => assert.ok(Math.abs(v - zoomed[i]) <= 1e-5 * Math.abs(zoomed[i]) + 1e-9, `the zoom comes back from the URL (${back} vs ${zoomed})`));
  await until(async () => (await page.textContent('#campaign-status').catch(() => '')) === 'finished', { timeout: 300000, what: 'finished after reload' });
  await page.click('#tab-generations');
  await until(async () => (await page.$$('#generation-rows tr')).length >= ZOOM_GENERATIONS, { what: 'every generation row' });
  await page.waitForTimeout(500);
  const gs = await page.$$eval('#generation-rows tr', (rs) => rs.map((r) => Number(r.dataset.generation)));
  assert.deepEqual(gs, Array.from({ length: ZOOM_GENERATIONS }, (_, i) => i + 1), 'no duplicate, no missing generation');
});

test('a deep link to an individual shows the same view', async () => {
  assert.ok(finishedId, 'the first test made a campaign');
  await page.goto(`${srv.url}/campaigns/${finishedId}?tab=generations&g=2`);
  await page.waitForSelector('.vt-row[data-index="3"] div');
  await page.click('.vt-row[data-index="3"]');
  await page.waitForSelector('#individual');
  const link = page.url();
  const hash = await page.getAttribute('#individual', 'data-individual');
  assert.match(link, new RegExp(`ind=${hash}`));
  const infix = await page.textContent('#ind-infix');
  await page.waitForSelector('#genealogy svg');
  await screenshots(page, 'campaign-individual');
  const other = await b.context.newPage();
  await other.goto(link);
  await other.waitForSelector(`#individual[data-individual="${hash}"]`);
  assert.equal(await other.textContent('#ind-infix'), infix);
  assert.equal(await other.getAttribute('#tab-individual', 'aria-selected'), 'true');
  const api = (await srv.api(`/campaigns/${finishedId}/individuals/${hash}`)).json;
  assert.equal(infix, api.infix);
  // Back returns to the table view.
  await page.goBack();
  await until(async () => (await page.getAttribute('#tab-generations', 'aria-selected')) === 'true', { what: 'back to the table' });
  await other.close();
});

test('list, map and compare pages', async () => {
  await page.goto(`${srv.url}/`);
  await page.waitForSelector('tr[data-id]');
  await screenshots(page, 'campaign-list');
  await page.goto(`${srv.url}/maps/${finishedId}`);
  await page.waitForSelector('#map-heat');
  await page.click('#map-heat', { position: { x: 30, y: 5 } });
  await page.waitForTimeout(1500);
  await screenshots(page, 'open-loop-map');
  const ids = (await srv.api('/campaigns')).json.map((c) => c.id).join(',');
  await page.goto(`${srv.url}/compare?ids=${ids}`);
  await page.waitForSelector('#compare-plot canvas');
  await screenshots(page, 'compare');
});
