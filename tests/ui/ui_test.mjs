// UI tests (ctest label `ui`): a real sph-service on a free loopback port with a temporary data
// folder, the real engine under mpirun, and Debian's headless Chromium driven by playwright-core.
//   node ui_test.mjs case-view   submit a 2-rank case by the API, follow it in the page
//   node ui_test.mjs bad-case    submit a bad case file by the page's form, see its error
// Environment: SPH_SERVICE_BIN, SPH_ENGINE, SPH_SOURCE_DIR, SPH_UI_OUT (screenshots),
// SPH_WEB_DIR (service/web: node_modules and dist), CHROMIUM (default /usr/bin/chromium),
// SPH_UI_SCREENSHOT_COPY (optional second copy of the case-view screenshot).
import { spawn } from 'node:child_process';
import { createRequire } from 'node:module';
import { copyFileSync, existsSync, mkdirSync, mkdtempSync, readFileSync, rmSync } from 'node:fs';
import { tmpdir } from 'node:os';
import { join } from 'node:path';
import assert from 'node:assert/strict';

const which = process.argv[2];
const env = (k, d) => process.env[k] ?? d;
const webDir = env('SPH_WEB_DIR');
const sourceDir = env('SPH_SOURCE_DIR');
const outDir = env('SPH_UI_OUT', process.cwd());
const chromiumPath = env('CHROMIUM', '/usr/bin/chromium');
const SKIP = 77;

if (!existsSync(chromiumPath)) {
  console.log(`SKIP: no Chromium at ${chromiumPath} (deploy/setup.sh installs Debian's chromium)`);
  process.exit(SKIP);
}
const { chromium } = createRequire(join(webDir, 'package.json'))('playwright-core');

const cleanups = [];
const log = (...a) => console.log(`[ui ${which}]`, ...a);

// ------------------------------------------------------------------ the service

async function startService() {
  const data = mkdtempSync(join(tmpdir(), 'sph-ui-'));
  cleanups.push(() => rmSync(data, { recursive: true, force: true }));
  const proc = spawn(env('SPH_SERVICE_BIN'), [
    '--listen', '127.0.0.1:0', '--data', data, '--engine', env('SPH_ENGINE'), '--max-ranks', '2',
    '--kill-grace', '1',
  ], { stdio: ['ignore', 'pipe', 'pipe'], env: { ...process.env, SPH_SERVICE_WEB_DIR: join(webDir, 'dist') } });
  let exited = false;
  const exitedP = new Promise((resolve) => proc.on('exit', () => { exited = true; resolve(); }));
  cleanups.push(async () => {
    if (exited) return;
    proc.kill('SIGTERM');
    const t = setTimeout(() => proc.kill('SIGKILL'), 10000);
    await exitedP;
    clearTimeout(t);
  });
  proc.stderr.on('data', (d) => process.stderr.write(`[sph-service] ${d}`));
  const port = await new Promise((resolve, reject) => {
    let out = '';
    const timer = setTimeout(() => reject(new Error(`sph-service did not start: ${out}`)), 20000);
    proc.stdout.on('data', (d) => {
      out += d;
      const m = out.match(/listening on http:\/\/[^:]+:(\d+)/);
      if (m) { clearTimeout(timer); resolve(Number(m[1])); }
    });
    proc.on('exit', (code) => { clearTimeout(timer); reject(new Error(`sph-service exited (${code}): ${out}`)); });
  });
  const token = readFileSync(join(data, 'token'), 'utf8').trim();
  const base = `http://127.0.0.1:${port}`;
  const api = async (path, options = {}) => {
    const res = await fetch(`${base}/api/v1${path}`, {
      ...options, headers: { Authorization: `Bearer ${token}`, 'Content-Type': 'application/json', ...(options.headers || {}) },
    });
    const body = await res.json();
    return { status: res.status, body };
  };
  // Never leave an engine behind: cancel whatever still runs before the service stops.
  cleanups.push(async () => {
    if (exited) return;
    const list = await api('/cases?limit=500').catch(() => null);
    for (const c of list?.body?.items ?? [])
      if (c.state === 'queued' || c.state === 'running') await api(`/cases/${c.id}/cancel`, { method: 'POST' }).catch(() => {});
    for (let i = 0; i < 100; ++i) {
      const l = await api('/cases?limit=500').catch(() => null);
      if (!l || !l.body.items.some((c) => c.state === 'queued' || c.state === 'running')) break;
      await new Promise((r) => setTimeout(r, 100));
    }
  });
  log(`sph-service on ${base}, data ${data}`);
  return { base, token, api };
}

// ------------------------------------------------------------------ the browser

async function startBrowser() {
  const profile = mkdtempSync(join(tmpdir(), 'sph-ui-chromium-'));
  cleanups.push(() => rmSync(profile, { recursive: true, force: true }));
  const context = await chromium.launchPersistentContext(profile, {
    executablePath: chromiumPath,
    headless: true,
    viewport: { width: 1360, height: 900 },
    args: ['--headless', '--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run',
      '--disable-background-networking', '--disable-component-update', '--disable-sync'],
  });
  cleanups.push(() => context.close());
  const page = context.pages()[0] ?? await context.newPage();
  page.setDefaultTimeout(45000);
  const problems = [];
  const urls = [];
  page.on('pageerror', (e) => problems.push(`page error: ${e.message}`));
  // Failed loads are checked by URL below (a refused case is an expected 400).
  page.on('console', (m) => { if (m.type() === 'error' && !/Failed to load resource/.test(m.text())) problems.push(`console: ${m.text()}`); });
  page.on('response', (r) => {
    const expected = r.status() === 400 && r.request().method() === 'POST' && r.url().endsWith('/api/v1/cases');
    if (r.status() >= 400 && !expected) problems.push(`${r.status()} ${r.request().method()} ${r.url()}`);
  });
  page.on('request', (r) => urls.push(r.url()));
  return { page, problems, urls };
}

async function enterToken(page, base, token) {
  const t0 = Date.now();
  await page.goto(`${base}/`);
  log(`page loaded in ${Date.now() - t0} ms`);
  await page.getByTestId('token-input').fill(token);
  await page.getByTestId('token-save').click();
  await page.getByTestId('case-list').waitFor();
  assert.equal(await page.evaluate(() => sessionStorage.getItem('sph_token')), token);
}

// ------------------------------------------------------------------ the tests

async function caseView() {
  const svc = await startService();
  const doc = JSON.parse(readFileSync(join(sourceDir, 'engine/cases/dam_break_2d.json'), 'utf8'));
  const sub = await svc.api('/cases', {
    method: 'POST',
    body: JSON.stringify({ name: 'ui dam break', ranks: 2, case: doc,
      overrides: { particle_spacing: 0.1, 'time.end': 0.3, 'output.snapshot_interval': 0.15 } }),
  });
  assert.equal(sub.status, 201, JSON.stringify(sub.body));
  const id = sub.body.id;
  log(`submitted case ${id}`);

  const { page, problems, urls } = await startBrowser();
  await enterToken(page, svc.base, svc.token);
  await page.locator(`[data-testid="case-list"] tr[data-case-id="${id}"] a`).click();
  await page.waitForURL(`${svc.base}/cases/${id}`);
  await page.locator('[data-testid="heatmap"][data-ranks="2"]').waitFor();
  log('heat map shows 2 ranks');

  // Let the case finish, then the page (it refreshes while the case runs) shows it completed.
  for (let i = 0; ; ++i) {
    const c = await svc.api(`/cases/${id}`);
    if (!['queued', 'running'].includes(c.body.state)) { assert.equal(c.body.state, 'completed', JSON.stringify(c.body)); break; }
    assert.ok(i < 600, 'case did not finish in 60 s');
    await new Promise((r) => setTimeout(r, 100));
  }
  await page.locator('[data-testid="case-state"]', { hasText: 'completed' }).waitFor();
  await page.locator('[data-testid="heatmap"][data-ranks="2"]').waitFor();
  const bins = Number(await page.getByTestId('heatmap').getAttribute('data-bins'));
  assert.ok(bins > 0, `data-bins ${bins}`);
  await page.locator('[data-testid="layout"][data-ranks="2"]').waitFor();
  await page.locator('[data-testid="artifacts"] a[data-kind="log"], [data-testid="artifacts"] a[data-kind="summary"]').first().waitFor();

  // Reload at /cases/{id}: the address is the view, and the token survives in sessionStorage.
  await page.reload();
  await page.locator('[data-testid="heatmap"][data-ranks="2"]').waitFor();
  await page.locator('[data-testid="case-state"]', { hasText: 'completed' }).waitFor();
  await page.locator('[data-testid="layout"][data-ranks="2"]').waitFor();
  // The metric switch redraws the map.
  await page.getByTestId('metric-select').selectOption('n_fluid');
  await page.locator('[data-testid="heatmap"][data-metric="n_fluid"][data-ranks="2"]').waitFor();
  await page.getByTestId('metric-select').selectOption('sph_time');
  await page.locator('[data-testid="heatmap"][data-metric="sph_time"][data-ranks="2"]').waitFor();
  // ECharts has drawn into the map's canvas.
  assert.ok(await page.locator('[data-testid="heatmap"] canvas').count() > 0);

  mkdirSync(outDir, { recursive: true });
  const shot = join(outDir, 'screenshot-case-view.png');
  await page.screenshot({ path: shot, fullPage: true });
  log(`screenshot ${shot}`);
  const copy = env('SPH_UI_SCREENSHOT_COPY');
  if (copy) copyFileSync(shot, copy);

  assert.ok(!urls.some((u) => u.includes(svc.token)), 'the token went into a URL');
  assert.deepEqual(problems, []);
}

async function badCase() {
  const svc = await startService();
  let t0 = Date.now();
  const { page, problems } = await startBrowser();
  log(`browser up in ${Date.now() - t0} ms`);
  await enterToken(page, svc.base, svc.token);
  const doc = JSON.parse(readFileSync(join(sourceDir, 'engine/cases/dam_break_2d.json'), 'utf8'));
  doc.particle_spacing = -0.01;
  await page.getByTestId('case-file').setInputFiles({
    name: 'bad_case.json', mimeType: 'application/json', buffer: Buffer.from(JSON.stringify(doc)),
  });
  await page.getByTestId('submit-button').click();
  const item = page.locator('[data-testid="submit-errors"] li[data-path="/case/particle_spacing"]');
  await item.waitFor();
  const text = await item.textContent();
  log(`shown: ${text}`);
  assert.match(text, /\/case\/particle_spacing/);
  // Nothing was queued.
  const list = await svc.api('/cases');
  assert.equal(list.body.items.length, 0);

  // A file that is not JSON is caught in the page.
  await page.getByTestId('case-file').setInputFiles({ name: 'x.json', mimeType: 'application/json', buffer: Buffer.from('{oops') });
  await page.getByTestId('submit-button').click();
  await page.locator('[data-testid="submit-errors"] li[data-path="case file"]').waitFor();
  assert.deepEqual(problems, []);
}

let rc = 0;
try {
  const t0 = Date.now();
  if (which === 'case-view') await caseView();
  else if (which === 'bad-case') await badCase();
  else throw new Error(`unknown test ${which}`);
  log(`passed in ${((Date.now() - t0) / 1000).toFixed(1)} s`);
} catch (e) {
  console.error(`[ui ${which}] FAILED:`, e);
  rc = 1;
} finally {
  for (const c of cleanups.reverse()) {
    try { await c(); } catch (e) { console.error('cleanup:', e.message); }
  }
}
process.exit(rc);
