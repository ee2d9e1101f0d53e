// Why: the system-identification page promises a researcher a model to judge: a job started from
// the form runs to its end with a progress bar, and every figure (Bode magnitude and phase, the
// Hankel singular values, the errors and the reconstruction, J_model against the map) is drawn
// with the server's numbers; the server's validation reaches the field; a robustness run shows J
// in each condition and the mean. Small sizes: each job takes a few seconds.

import { after, before, test } from 'node:test';
import assert from 'node:assert/strict';
import { browser, screenshots, startServer, until } from './harness.mjs';

let srv; let b; let page;

before(async () => { srv = await startServer(); b = await browser(); page = b.page; });
after(async () => { await b?.close(); await srv?.stop(); });

/** Pixels of a chart's canvas that are not the background: the chart drew something. */
const inked = (sel) => page.$eval(`${sel} canvas`, (c) => {
  const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
  let n = 0;
  for (let i = 3; i < d.length; i += 4 * 7) if (d[i] > 0) n++;
  return n;
});

test('a small identification runs through the page and every figure has its data', async () => {
  await page.goto(`${srv.url}/sysid`);
  // The server's message arrives at the field at fault, and nothing starts.
  await page.fill('#sysid-order', '0');
  await page.click('#sysid-run');
  const msg = page.locator('[data-field="order"] .field-error');
  await until(async () => (await msg.textContent()).length > 0, { what: 'a message at the order field' });
  assert.match(await msg.textContent(), /order/);
  assert.equal(await page.getAttribute('#sysid-order', 'aria-invalid'), 'true');
  assert.doesNotMatch(page.url(), /job=/);

  await page.fill('#sysid-order', '6');
  await page.fill('#sysid-repeats', '4');
  await page.click('#sysid-form details summary');
  await page.fill('#sysid-observer', '8');
  await page.fill('#sysid-markov', '40');
  await page.fill('#sysid-trun', '10');
  await page.fill('#sysid-mapseeds', '1');
  await screenshots(page, 'sysid-form');
  await page.click('#sysid-run');
  await page.waitForURL(/job=\d+/);
  const id = Number(new URL(page.url()).searchParams.get('job'));
  await until(async () => (await page.getAttribute('#sysid-result', 'data-done')) === 'true', { timeout: 120000, what: 'the identification' });
  assert.equal(await page.getAttribute('#sysid-progress', 'data-status'), 'finished');
  assert.equal(await page.getAttribute('#sysid-progress', 'data-done'), await page.getAttribute('#sysid-progress', 'data-total'));

  const job = (await srv.api(`/sysid/${id}`)).json;
  assert.equal(job.status, 'finished');
  const r = job.result;
  assert.equal(r.order, 6);
  const nf = r.bode.freq_hz.length;
  const pts = async (sel) => Number(await page.getAttribute(sel, 'data-points'));
  // Five probes shown by default, every frequency of each.
  assert.equal(await page.getAttribute('#sysid-bode-mag', 'data-series'), '5');
  assert.equal(await pts('#sysid-bode-mag'), 5 * nf);
  assert.equal(await pts('#sysid-bode-phase'), 5 * nf);
  assert.equal(await pts('#sysid-hankel'), r.hankel_singular_values.length);
  assert.equal(await pts('#sysid-errors'), 4 * r.prediction_error.length);
  assert.equal(await pts('#sysid-sweep'), 2 * r.order_sweep.length);
  assert.ok(await pts('#sysid-reconstruction') > 100, 'the held-out window');
  const at50 = r.j_model.filter((p) => p.dc === 0.5);
  assert.ok(at50.length > 10);
  assert.equal(await pts('#sysid-jmodel'), 3 * at50.length, 'J_model, J_K and J_W of the map at dc 50 %');
  for (const sel of ['#sysid-bode-mag', '#sysid-bode-phase', '#sysid-hankel', '#sysid-errors', '#sysid-reconstruction', '#sysid-jmodel']) {
    assert.ok(await inked(sel) > 200, `${sel} drew on its canvas`);
  }
  // The numbers on the page are the server's.
  const total = await page.textContent('#sysid-error-total');
  assert.ok(total.startsWith(String(Number(r.prediction_error_total.toPrecision(3)))), `${total} vs ${r.prediction_error_total}`);
  // Another probe for the reconstruction goes into the URL.
  await page.selectOption('#sysid-probe', '4');
  await until(async () => /probe=4/.test(page.url()), { what: 'the probe in the URL' });
  await screenshots(page, 'sysid-result');
  await page.locator('#sysid-jmodel').scrollIntoViewIfNeeded();
  await screenshots(page, 'sysid-jmodel');

  // A reload of the link shows the same result without running anything.
  await page.reload();
  await until(async () => (await page.getAttribute('#sysid-result', 'data-done')) === 'true', { what: 'the result after a reload' });
  assert.equal(await page.inputValue('#sysid-probe'), '4');
  assert.deepEqual(b.errors.filter((e) => !/status of 4\d\d/.test(e)), [], 'no errors in the page');
});

test('a robustness run shows J in each condition and the mean', async () => {
  await page.goto(`${srv.url}/sysid`);
  await page.waitForSelector('#robust-form');
  // A law that does not parse: the column, at the law.
  await page.check('#robust-kind-law');
  await page.fill('#robust-law', '(+ S0 (* 2 S1)');
  await page.click('#robust-run');
  const lawMsg = page.locator('[data-field="law"] .field-error');
  await until(async () => /column/.test(await lawMsg.textContent()), { what: 'the parse error at the law' });

  await page.check('#robust-kind-forcing');
  await page.fill('#robust-f', '19');
  await page.fill('#robust-dc', '0.5');
  await page.fill('#robust-t', '1');
  await page.fill('#robust-evaluations', '2');
  await page.click('#robust-run');
  await page.waitForURL(/robust=\d+/);
  const id = Number(new URL(page.url()).searchParams.get('robust'));
  await until(async () => (await page.getAttribute('#robust-result', 'data-done')) === 'true', { timeout: 120000, what: 'the robustness run' });
  const job = (await srv.api(`/robust/${id}`)).json;
  assert.equal(job.status, 'finished');
  const rows = await page.$$eval('#robust-table tbody tr[data-condition]', (rs) => rs.map((r) => [r.dataset.condition, r.children[2].textContent, r.children[3].textContent]));
  assert.deepEqual(rows.map((r) => r.slice(0, 2)), [['ls', 'training'], ['hs', 'test']]);
  const num4 = (x) => String(Number(x.toPrecision(4)));
  assert.deepEqual(rows.map((r) => r[2]), job.result.conditions.map((c) => num4(c.j_mean)));
  assert.equal(await page.textContent('#robust-table .robust-mean'), num4(job.result.mean_j));
  // Every evaluation is a dot of the chart.
  assert.equal(await page.$$eval('#robust-chart circle', (c) => c.length), 4);
  await page.locator('#robust-form').scrollIntoViewIfNeeded();
  await screenshots(page, 'robustness');
  assert.deepEqual(b.errors.filter((e) => !/status of 4\d\d/.test(e)), [], 'no errors in the page');
});
