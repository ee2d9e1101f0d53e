// Why: a server bound for colleagues runs with --token; the page must ask for it once, keep it for
// the browser session (reloads and navigation do not ask again), and use it for REST and SSE.

import { after, before, test } from 'node:test';
import assert from 'node:assert/strict';
import { browser, screenshots, startServer, until } from './harness.mjs';

const TOKEN = 'e2e-secret-token';
let srv; let b;
before(async () => { srv = await startServer({ token: TOKEN }); b = await browser(); });
after(async () => { await b?.close(); await srv?.stop(); });

test('with --token the page asks once, keeps it for the session, and works', async () => {
  const page = b.page;
  const anon = await fetch(`${srv.url}/api/v1/campaigns`);
  assert.equal(anon.status, 401, 'the API refuses a request without the token');
  let prompts = 0;
  await page.exposeFunction('__countPrompt', () => { prompts++; });
  await page.addInitScript(() => {
    const show = HTMLDialogElement.prototype.showModal;
    HTMLDialogElement.prototype.showModal = function () { window.__countPrompt(); return show.call(this); };
  });
  await page.goto(`${srv.url}/`);
  await page.waitForSelector('#token-dialog[open]');
  await screenshots(page, 'token-prompt');
  await page.fill('#token-input', TOKEN);
  await page.click('#token-form button[type=submit]');
  await until(async () => (await page.textContent('#view')).includes('No campaigns yet'), { what: 'the list after the token' });
  // The list's event stream (all campaigns) carries the token in its query.
  await until(async () => (await page.textContent('#conn')).includes('live'), { what: 'the event stream with the token' });
  const created = await srv.api('/campaigns', { method: 'POST', body: await srv.presetConfig('maxw-ls-200-small', { name: 'e2e token', 'gp.generations': 3, 'gp.population': { first: 300, rest: 300 }, t: 8 }) });
  assert.equal(created.status, 201);
  await page.click('a[data-nav=new]');
  await page.waitForSelector('#preset');
  await page.goto(`${srv.url}/campaigns/${created.json.id}`);
  await until(async () => (await page.textContent('#campaign-status')) === 'finished', { timeout: 240000, what: 'finished' });
  await until(async () => (await page.getAttribute('#gen-counter', 'data-generation')) === '3', { what: 'the last generation shown' });
  assert.equal(prompts, 1, 'asked exactly once');
  assert.equal(await page.$('#token-dialog[open]'), null);
});
