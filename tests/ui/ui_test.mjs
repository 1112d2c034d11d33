// UI tests (ctest label `ui`): a real sph-service on a free loopback port with a temporary data
// folder, the real engine under mpirun, and Debian's headless Chromium driven by playwright-core.
//   node ui_test.mjs case-view   submit a 2-rank case by the API, follow it in the page
//   node ui_test.mjs bad-case    submit a bad case file by the page's form, see its error
//   node ui_test.mjs first-load  first paint within budget, assets stored compressed, cached
//   node ui_test.mjs failed-case a case the engine refuses: its reason whole, with JSON paths
//   node ui_test.mjs access      wrong token, missing case (polling stops), idle list refresh,
//                                double-click submits once with an Idempotency-Key
//   node ui_test.mjs live-gauges gauges on the page while the engine runs (2 ranks)
//   node ui_test.mjs phone       390x844: no horizontal scroll, the heat map not squeezed
//   node ui_test.mjs cancel      the summary while a 2-rank case runs, then its cancel button
//   node ui_test.mjs compare     two cases picked in the list, side by side, accuracy vs cost
//   node ui_test.mjs snapshot-100k  the particle viewer draws a 98,568-particle snapshot whole
//   node ui_test.mjs keyboard    the list and the case actions by keyboard only: rows, Enter,
//                                the case JSON dialog, download all (.tar.gz), clone with overrides
//   node ui_test.mjs resume      a cancelled run with checkpoints: its Resume button relaunches it
//   node ui_test.mjs solids      solids of a resolved case drawn in the layout and the viewer
//   node ui_test.mjs wedge       a falling wedge's velocity and force against Zhao et al. (1996)
// Environment: SPH_SERVICE_BIN, SPH_ENGINE, SPH_SOURCE_DIR, SPH_UI_OUT (screenshots),
// SPH_WEB_DIR (service/web: node_modules and dist), CHROMIUM (default /usr/bin/chromium),
// SPH_UI_SCREENSHOT_COPY (optional second copy of the case-view screenshot).
import { spawn, execFileSync } from 'node:child_process';
import http from 'node:http';
import { createRequire } from 'node:module';
import { copyFileSync, existsSync, mkdirSync, mkdtempSync, readFileSync, rmSync, writeFileSync } from 'node:fs';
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

async function startService({ engine = env('SPH_ENGINE') } = {}) {
  const data = mkdtempSync(join(tmpdir(), 'sph-ui-'));
  cleanups.push(() => rmSync(data, { recursive: true, force: true }));
  const proc = spawn(env('SPH_SERVICE_BIN'), [
    '--listen', '127.0.0.1:0', '--data', data, '--engine', engine, '--max-ranks', '2',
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
  return { base, token, api, data };
}

// ------------------------------------------------------------------ the browser

async function startBrowser({ viewport = { width: 1360, height: 900 }, downloads = false } = {}) {
  const profile = mkdtempSync(join(tmpdir(), 'sph-ui-chromium-'));
  cleanups.push(() => rmSync(profile, { recursive: true, force: true }));
  const context = await chromium.launchPersistentContext(profile, {
    executablePath: chromiumPath,
    headless: true,
    viewport,
    acceptDownloads: downloads,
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
  // The summary of an ended run is the engine's: its numbers, per rank.
  const summary = page.locator('[data-testid="summary"][data-state="completed"][data-ranks="2"]');
  await summary.waitFor();
  const engineSummary = (await svc.api(`/cases/${id}/summary`)).body.engine;
  const summaryText = await summary.textContent();
  assert.match(summaryText, new RegExp(`${Number(engineSummary.peak_rss_mib).toPrecision(3)} MiB per rank`));
  assert.match(summaryText, /E_max mean \/ max/);
  assert.equal(await summary.locator('[data-testid="summary-ranks"] tbody tr').count(), 2);
  assert.match(summaryText, /halo \(s\)/);

  // The snapshot viewer draws every point of the served view; the view is downsampled by id.
  const snaps = (await svc.api(`/cases/${id}/artifacts`)).body.items.filter((it) => it.kind === 'snapshot').map((it) => it.name).sort();
  assert.equal(snaps.length, 3, JSON.stringify(snaps));
  const full = (await svc.api(`/cases/${id}/snapshots/${snaps.at(-1)}`)).body;
  assert.equal(full.n, full.n_total);
  assert.equal(full.position.length, full.n * 2);
  assert.ok(full.n > 0 && full.pressure.length === full.n && full.speed.length === full.n);
  const few = (await svc.api(`/cases/${id}/snapshots/${snaps.at(-1)}?max_points=50`)).body;
  assert.equal(few.stride, Math.ceil(full.n_total / 50));
  assert.equal(few.n, Math.ceil(full.n_total / few.stride));
  assert.deepEqual(few.position.slice(0, 4), full.position.slice(0, 2).concat(full.position.slice(2 * few.stride, 2 * few.stride + 2)));
  assert.equal((await svc.api(`/cases/${id}/snapshots/case.json`)).status, 400);
  assert.equal((await svc.api(`/cases/${id}/snapshots/particles_09999.h5`)).status, 404);
  const viewer = page.locator(`[data-testid="snapshot-viewer"][data-snapshot="${snaps.at(-1)}"]`);
  await viewer.waitFor();
  assert.equal(Number(await viewer.getAttribute('data-points')), full.n);
  log(`snapshot viewer: ${full.n} points, drawn in ${await viewer.getAttribute('data-draw-ms')} ms`);
  await page.getByTestId('snapshot-colour').selectOption('rank');
  await page.locator('[data-testid="snapshot-viewer"][data-colour="rank"]').waitFor();
  await page.getByTestId('snapshot-select').selectOption(snaps[0]);
  await page.locator(`[data-testid="snapshot-viewer"][data-snapshot="${snaps[0]}"]`).waitFor();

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
  // A time window from the API: every bin of the map lies inside it.
  await page.getByTestId('heat-from').fill('0.1');
  await page.getByTestId('heat-to').fill('0.2');
  await page.getByTestId('heat-to').press('Enter');
  await page.getByTestId('heat-to').blur();
  await page.locator('[data-testid="heatmap"][data-window="&from=0.1&to=0.2"]').waitFor();
  const win = (await svc.api(`/cases/${id}/heatmap?metric=sph_time&bins=200&from=0.1&to=0.2`)).body;
  assert.ok(win.t[0] >= 0.1 - 1e-9 && win.t_end.at(-1) <= 0.2 + 1e-9, JSON.stringify([win.t[0], win.t_end.at(-1)]));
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

// First load: the page paints within FIRST_PAINT_BUDGET_MS on loopback (measured 0.18-0.52 s on
// 2 cores at load average 14; brotli per request made it 4-6.5 s), the hashed assets are sent precompressed
// and immutable, index.html revalidates by ETag (304), and a second visit takes the script and
// the style sheet from the browser's cache without asking the service.
const FIRST_PAINT_BUDGET_MS = 1000;

async function firstLoad() {
  const svc = await startService();
  const index = await fetch(`${svc.base}/`, { headers: { 'Accept-Encoding': 'br, gzip' } });
  assert.equal(index.status, 200);
  assert.equal(index.headers.get('cache-control'), 'no-cache');
  const etag = index.headers.get('etag');
  assert.ok(etag, 'index.html has no ETag');
  const html = await index.text();
  const assets = [...html.matchAll(/\/assets\/([a-z]+-[0-9a-f]{16}\.(?:js|css))/g)].map((m) => m[1]);
  assert.equal(assets.length, 2, `hashed asset names in index.html: ${assets}`);
  const again = await fetch(`${svc.base}/`, { headers: { 'If-None-Match': etag } });
  assert.equal(again.status, 304);
  // Each coding is the file build.mjs stored, byte for byte (node:http does not decode), so
  // nothing is compressed per request.
  const raw = (name, coding) => new Promise((resolve, reject) => {
    http.get(`${svc.base}/assets/${name}`, { headers: { 'Accept-Encoding': coding } }, (res) => {
      const chunks = [];
      res.on('data', (d) => chunks.push(d));
      res.on('end', () => resolve({ res, body: Buffer.concat(chunks) }));
    }).on('error', reject);
  });
  for (const name of assets) {
    for (const [coding, suffix] of [['br', '.br'], ['gzip', '.gz'], ['identity', '']]) {
      const t0 = performance.now();
      const { res, body } = await raw(name, coding);
      const ms = performance.now() - t0;
      assert.equal(res.statusCode, 200);
      assert.equal(res.headers['content-encoding'] ?? 'identity', coding, `${name} ${coding}`);
      assert.equal(res.headers['cache-control'], 'public, max-age=31536000, immutable');
      assert.match(res.headers.vary ?? '', /Accept-Encoding/);
      assert.ok(res.headers.etag);
      assert.ok(body.equals(readFileSync(join(webDir, 'dist', 'assets', name + suffix))), `${name} as ${coding} is not the stored file`);
      log(`${name} ${coding}: ${body.length} bytes in ${ms.toFixed(0)} ms`);
    }
  }
  const script = assets.find((n) => n.endsWith('.js'));
  const size = Number((await fetch(`${svc.base}/assets/${script}`, { headers: { 'Accept-Encoding': 'identity' } })).headers.get('content-length'));
  // Only the ECharts parts used: the whole prebuilt ECharts alone is 1.1 MB.
  assert.ok(size < 800 * 1024, `script ${size} bytes`);

  const { page, problems } = await startBrowser();
  const paint = async () => page.evaluate(() => new Promise((resolve) => {
    const have = () => performance.getEntriesByName('first-contentful-paint')[0];
    if (have()) return resolve(have().startTime);
    new PerformanceObserver((l) => resolve(l.getEntries()[0].startTime)).observe({ type: 'paint', buffered: true });
  }));
  await page.goto(`${svc.base}/`);
  await page.getByTestId('token-input').waitFor();
  const first = await paint();
  log(`first contentful paint ${first.toFixed(0)} ms`);
  assert.ok(first < FIRST_PAINT_BUDGET_MS, `first paint ${first.toFixed(0)} ms, budget ${FIRST_PAINT_BUDGET_MS} ms`);
  // A second visit: the hashed assets come from the cache (transferSize 0: no request at all).
  await page.goto('about:blank');
  await page.goto(`${svc.base}/`);
  await page.getByTestId('token-input').waitFor();
  const second = await paint();
  const transfers = await page.evaluate(() => performance.getEntriesByType('resource')
    .filter((e) => e.name.includes('/assets/')).map((e) => [e.name, e.transferSize]));
  log(`second visit: paint ${second.toFixed(0)} ms, asset transfers ${JSON.stringify(transfers)}`);
  assert.equal(transfers.length, 2);
  for (const [name, bytes] of transfers) assert.equal(bytes, 0, `${name} was fetched again`);
  mkdirSync(outDir, { recursive: true });
  await page.screenshot({ path: join(outDir, 'screenshot-first-load.png') });
  assert.deepEqual(problems, []);
}

// A case the engine refuses at run time (tests/ui/refusing_engine.sh speaks the engine's
// "invalid case" format): the list shows the reason, the case view the whole reason and each
// JSON path, and no empty charts. An override's error names the override, not /case/...
async function failedCase() {
  const svc = await startService({ engine: join(sourceDir, 'tests/ui/refusing_engine.sh') });
  const doc = JSON.parse(readFileSync(join(sourceDir, 'engine/cases/dam_break_2d.json'), 'utf8'));
  const sub = await svc.api('/cases', { method: 'POST', body: JSON.stringify({ name: 'refused', ranks: 1, case: doc }) });
  assert.equal(sub.status, 201, JSON.stringify(sub.body));
  const id = sub.body.id;
  for (let i = 0; ; ++i) {
    const c = await svc.api(`/cases/${id}`);
    if (c.body.state === 'failed') break;
    assert.ok(i < 300 && !['completed', 'cancelled'].includes(c.body.state), JSON.stringify(c.body));
    await new Promise((r) => setTimeout(r, 100));
  }
  const { page, problems } = await startBrowser();
  await enterToken(page, svc.base, svc.token);
  const reason = page.locator(`[data-testid="case-list"] tr[data-case-id="${id}"] [data-testid="case-reason"]`);
  await reason.waitFor();
  assert.match(await reason.textContent(), /refused the case.*invalid case: \/fluid_blocks\/0\/max: the block reaches/);
  await page.locator(`[data-testid="case-list"] tr[data-case-id="${id}"] a`).click();
  const box = page.getByTestId('case-error');
  await box.waitFor();
  const text = await box.textContent();
  log(`case-error: ${text.slice(0, 200)}`);
  assert.match(text, /exit code 2/);
  for (const path of ['/fluid_blocks/0/max', '/gauges/1/x']) {
    const li = box.locator(`li[data-path="${path}"]`);
    await li.waitFor();
    assert.match(await li.textContent(), path === '/gauges/1/x' ? /expected 0 <= x <= 1\.6/ : /tank\.max\[0\] = 1\.6 m\); expected a box inside the tank/);
  }
  assert.equal(await page.getByTestId('heatmap').isVisible(), false, 'a failed case without telemetry draws an empty heat map');
  mkdirSync(outDir, { recursive: true });
  await page.screenshot({ path: join(outDir, 'screenshot-failed-case.png'), fullPage: true });

  // Through the form: an override the validator refuses is reported at /overrides/time.end.
  await page.goto(`${svc.base}/`);
  await page.getByTestId('case-text').fill(JSON.stringify(doc));
  await page.getByTestId('case-overrides').fill('{"time.end": -1}');
  await page.getByTestId('submit-button').click();
  await page.locator('[data-testid="submit-errors"] li[data-path="/overrides/time.end"]').waitFor();
  assert.equal(await page.locator('[data-testid="submit-errors"] li[data-path^="/case/"]').count(), 0);
  assert.deepEqual(problems, []);
}

async function access() {
  const svc = await startService({ engine: join(sourceDir, 'tests/ui/refusing_engine.sh') });
  const { page, problems } = await startBrowser();
  const apiCalls = [];
  page.on('request', (r) => { if (r.url().includes('/api/v1/')) apiCalls.push({ method: r.method(), url: r.url(), headers: r.headers() }); });
  const expected401 = [];
  // A wrong token: a clear message, the token form again, and no more requests.
  await page.goto(`${svc.base}/`);
  await page.evaluate(() => sessionStorage.setItem('sph_token', 'not-the-token'));
  await page.goto(`${svc.base}/`);
  await page.getByTestId('token-form').waitFor();
  await page.locator('#banner', { hasText: 'refused the token' }).waitFor();
  const after401 = apiCalls.length;
  await page.waitForTimeout(5500);
  assert.equal(apiCalls.length, after401, `the page kept polling with a refused token: ${apiCalls.slice(after401).map((c) => c.url)}`);
  expected401.push(...problems.splice(0).filter((p) => /^401 /.test(p)));
  assert.ok(expected401.length >= 1);
  assert.deepEqual(problems, []);

  // A missing case: a clear message and one request only.
  await page.getByTestId('token-input').fill(svc.token);
  await page.getByTestId('token-save').click();
  await page.getByTestId('case-list').waitFor();
  await page.goto(`${svc.base}/cases/999`);
  await page.locator('#banner', { hasText: 'There is no case 999' }).waitFor();
  await page.waitForTimeout(4500);
  const asked = apiCalls.filter((c) => c.url.endsWith('/api/v1/cases/999')).length;
  assert.equal(asked, 1, `GET /cases/999 asked ${asked} times`);
  assert.ok(problems.every((p) => /^404 GET .*\/api\/v1\/cases\/999$/.test(p)), problems.join('; '));
  problems.length = 0;

  // The list refreshes while nothing runs: a case submitted by the API appears.
  await page.goto(`${svc.base}/`);
  await page.getByTestId('case-list').waitFor();
  await page.locator('[data-testid="case-list"] td', { hasText: 'no cases yet' }).waitFor();
  const doc = JSON.parse(readFileSync(join(sourceDir, 'engine/cases/dam_break_2d.json'), 'utf8'));
  const sub = await svc.api('/cases', { method: 'POST', body: JSON.stringify({ name: 'by the api', ranks: 1, case: doc }) });
  assert.equal(sub.status, 201);
  await page.locator(`[data-testid="case-list"] tr[data-case-id="${sub.body.id}"]`).waitFor({ timeout: 15000 });

  // A double click on Submit queues one case, sent with an Idempotency-Key.
  await page.getByTestId('case-text').fill(JSON.stringify(doc));
  await page.getByTestId('case-name').fill('double click');
  await page.getByTestId('submit-button').dblclick();
  const created = await page.getByTestId('submit-result').locator('a').textContent();
  // The list shows the new case at once (the form kicks the list's refresh).
  await page.locator(`[data-testid="case-list"] tr[data-case-id="${created.replace('case ', '')}"]`).waitFor({ timeout: 3000 });
  await page.waitForTimeout(500);
  const posts = apiCalls.filter((c) => c.method === 'POST' && c.url.endsWith('/api/v1/cases'));
  assert.equal(posts.length, 1, `${posts.length} POSTs for a double click`);
  assert.match(posts[0].headers['idempotency-key'] ?? '', /^[0-9a-f]{32}$/);
  const list = await svc.api('/cases?limit=100');
  assert.equal(list.body.items.filter((c) => c.name === 'double click').length, 1);
  mkdirSync(outDir, { recursive: true });
  await page.screenshot({ path: join(outDir, 'screenshot-access.png'), fullPage: true });
  assert.deepEqual(problems, []);
}

// A long 2-rank dam break (cancelled by the cleanup): the case and its /gauges while it runs.
async function submitLongRun(svc) {
  const doc = JSON.parse(readFileSync(join(sourceDir, 'engine/cases/dam_break_2d.json'), 'utf8'));
  const sub = await svc.api('/cases', {
    method: 'POST',
    body: JSON.stringify({ name: 'long dam break', ranks: 2, case: doc,
      overrides: { particle_spacing: 0.1, 'time.end': 30, 'output.snapshot_interval': 30, 'output.gauge_interval': 0.005 } }),
  });
  assert.equal(sub.status, 201, JSON.stringify(sub.body));
  return sub.body.id;
}

async function waitRunningPast(svc, id, t) {
  for (let i = 0; ; ++i) {
    const c = await svc.api(`/cases/${id}`);
    assert.ok(['queued', 'running'].includes(c.body.state), `the long run ended: ${JSON.stringify(c.body)}`);
    if (c.body.state === 'running' && c.body.sim_time >= t) return c.body;
    assert.ok(i < 600, `the run did not reach t = ${t} s in 60 s`);
    await new Promise((r) => setTimeout(r, 100));
  }
}

// Live gauges: the engine flushes gauges.csv per row, so while the telemetry says t >= 0.1 s,
// /gauges already holds the rows up to about there (every 0.005 s: at least 15 of them; a
// buffered file showed none until ~80 rows filled its buffer, or the run's end), and the page
// draws them while the case runs.
async function liveGauges() {
  const svc = await startService();
  const id = await submitLongRun(svc);
  const { page, problems } = await startBrowser();
  await enterToken(page, svc.base, svc.token);
  await page.goto(`${svc.base}/cases/${id}`);
  const c = await waitRunningPast(svc, id, 0.1);
  const g = await svc.api(`/cases/${id}/gauges`);
  log(`telemetry t = ${c.sim_time} s: ${g.body.t.length} gauge rows, last t = ${g.body.t.at(-1)} s`);
  assert.ok(g.body.t.length >= 15, `${g.body.t.length} gauge rows at t = ${c.sim_time} s`);
  assert.ok(g.body.names.includes('p_wall_001H'));
  // The page draws them while the state is still running.
  await page.waitForFunction(() => Number(document.querySelector('[data-testid="gauges-chart"]').dataset.rows) >= 15, null, { timeout: 15000 });
  const state = await svc.api(`/cases/${id}`);
  assert.equal(state.body.state, 'running');
  await page.locator('[data-testid="case-state"]', { hasText: 'running' }).waitFor();
  assert.equal(await page.getByText('This case has no front gauge').count(), 0);
  // The front against Martin & Moyce from /accuracy's curve: the run's rows and the 15 of Table 2.
  await page.locator('[data-testid="front-chart"][data-reference-points="15"]').waitFor();
  assert.ok(Number(await page.getByTestId('front-chart').getAttribute('data-points')) > 0);
  mkdirSync(outDir, { recursive: true });
  await page.screenshot({ path: join(outDir, 'screenshot-live-gauges.png'), fullPage: true });
  assert.deepEqual(problems, []);
}

// A phone, 390x844: neither the list nor the case view scrolls sideways, and the heat map's
// plot keeps most of the width (a fixed 190 px of margins left it 130 px).
async function phone() {
  const svc = await startService();
  const id = await submitLongRun(svc);
  const { page, problems } = await startBrowser({ viewport: { width: 390, height: 844 } });
  await enterToken(page, svc.base, svc.token);
  await page.locator(`[data-testid="case-list"] tr[data-case-id="${id}"]`).waitFor();
  const overflow = () => page.evaluate(() => document.documentElement.scrollWidth - document.documentElement.clientWidth);
  assert.equal(await overflow(), 0, 'the list scrolls sideways');
  await page.screenshot({ path: join(outDir, 'screenshot-phone-list.png'), fullPage: true });
  await page.locator(`[data-testid="case-list"] tr[data-case-id="${id}"] a`).click();
  await waitRunningPast(svc, id, 0.05);
  await page.locator('[data-testid="heatmap"][data-ranks="2"]').waitFor();
  await page.waitForFunction(() => Number(document.querySelector('[data-testid="gauges-chart"]').dataset.rows) > 0, null, { timeout: 15000 });
  assert.equal(await overflow(), 0, 'the case view scrolls sideways');
  const plot = Number(await page.getByTestId('heatmap').getAttribute('data-plot-width'));
  log(`heat map plot width ${plot} px at 390 px`);
  assert.ok(plot >= 280, `heat map plot ${plot} px wide`);
  mkdirSync(outDir, { recursive: true });
  await page.screenshot({ path: join(outDir, 'screenshot-phone-case.png'), fullPage: true });
  assert.deepEqual(problems, []);
}

async function cancel() {
  const svc = await startService();
  const id = await submitLongRun(svc);
  const { page, problems } = await startBrowser();
  await enterToken(page, svc.base, svc.token);
  await page.goto(`${svc.base}/cases/${id}`);
  await waitRunningPast(svc, id, 0.05);
  // The summary while it runs: the telemetry's totals for both ranks, an ETA and steps per second.
  const summary = page.locator('[data-testid="summary"][data-state="running"][data-ranks="2"]');
  await summary.waitFor();
  // The summary drawn from a record read before the run's first telemetry has no ETA yet; a
  // later refresh (every 2 s) draws one.
  const withEta = page.locator('[data-testid="summary"][data-state="running"][data-ranks="2"]', { hasNotText: 'ETA–' });
  try {
    await withEta.waitFor({ timeout: 20000 });
  } catch (e) {
    const rec = await svc.api(`/cases/${id}`);
    const seen = await summary.textContent().catch(() => '(none)');
    const banner = await page.locator('#banner').textContent().catch(() => '(none)');
    throw new Error(`no ETA in 20 s: summary "${seen}", banner "${banner}", record ${JSON.stringify(rec.body)}`);
  }
  const text = await withEta.textContent();
  assert.match(text, /so far/);
  assert.match(text, /steps per second\d/);
  await page.screenshot({ path: join(outDir, 'screenshot-summary.png'), fullPage: true });
  const button = page.getByTestId('cancel');
  await button.waitFor();
  await button.click();
  await page.locator('[data-testid="case-state"]', { hasText: 'cancelled' }).waitFor({ timeout: 30000 });
  assert.equal((await svc.api(`/cases/${id}`)).body.state, 'cancelled');
  assert.equal(await button.isVisible(), false);
  mkdirSync(outDir, { recursive: true });
  await page.screenshot({ path: join(outDir, 'screenshot-cancel.png'), fullPage: true });
  assert.deepEqual(problems, []);
}

async function compare() {
  const svc = await startService();
  const doc = JSON.parse(readFileSync(join(sourceDir, 'engine/cases/dam_break_2d.json'), 'utf8'));
  const ids = [];
  for (const ranks of [1, 2]) {
    const sub = await svc.api('/cases', { method: 'POST', body: JSON.stringify({ name: `compare ${ranks}`, ranks, case: doc,
      overrides: { particle_spacing: 0.1, 'time.end': 0.3, 'output.snapshot_interval': 0.3 } }) });
    assert.equal(sub.status, 201, JSON.stringify(sub.body));
    ids.push(sub.body.id);
  }
  const { page, problems } = await startBrowser();
  await enterToken(page, svc.base, svc.token);
  for (const id of ids) await page.locator(`[data-testid="case-list"] tr[data-case-id="${id}"] [data-testid="compare-pick"]`).check();
  await page.getByTestId('compare-link').click();
  await page.waitForURL(`${svc.base}/compare?cases=${ids.join(',')}`);
  const view = page.locator(`[data-testid="compare"][data-cases="${ids.join(',')}"]`);
  await view.waitFor();
  // Live: it follows both runs to their end, then each side shows its own ranks and numbers.
  for (const id of ids)
    for (let i = 0; ; ++i) {
      const c = await svc.api(`/cases/${id}`);
      if (c.body.state === 'completed') break;
      assert.ok(i < 900 && ['queued', 'running'].includes(c.body.state), JSON.stringify(c.body));
      await new Promise((r) => setTimeout(r, 100));
    }
  for (const id of ids)
    await view.locator(`[data-testid="compare-summary"][data-case-id="${id}"][data-state="completed"]`).waitFor({ timeout: 15000 });
  // Accuracy against cost reads the service's /accuracy (the study's metric), front RMS first.
  await page.locator('[data-testid="compare-cost"][data-points="2"][data-metric="front_rms_H"]').waitFor({ timeout: 15000 });
  for (const id of ids) {
    const acc = (await svc.api(`/cases/${id}/accuracy`)).body;
    assert.equal(acc.complete, true);
    assert.ok(acc.metrics.front_rms_H > 0, JSON.stringify(acc));
    const facts = await view.locator(`[data-testid="compare-summary"][data-case-id="${id}"]`).textContent();
    assert.ok(facts.includes(`${acc.metrics.front_rms_H.toPrecision(3)} (${acc.metrics.front_points} points)`), facts);
  }
  await view.locator(`[data-testid="compare-heatmap"][data-case-id="${ids[0]}"][data-ranks="1"]`).waitFor();
  await view.locator(`[data-testid="compare-heatmap"][data-case-id="${ids[1]}"][data-ranks="2"]`).waitFor();
  for (const id of ids) {
    const facts = await view.locator(`[data-testid="compare-summary"][data-case-id="${id}"]`).textContent();
    assert.match(facts, /front RMS d\/H vs M&M\d/);
    assert.match(facts, /core-µs per particle-step\d/);
  }
  // Ranks and load balancing do not change the physics: the two fronts, and so their RMS, agree.
  const rms = await view.locator('[data-testid="compare-summary"] dd').evaluateAll((dds) =>
    dds.filter((dd) => dd.previousElementSibling.textContent.startsWith('front RMS')).map((dd) => dd.textContent));
  assert.equal(rms.length, 2);
  assert.equal(rms[0], rms[1], `front RMS differs between 1 and 2 ranks: ${rms}`);
  mkdirSync(outDir, { recursive: true });
  await page.screenshot({ path: join(outDir, 'screenshot-compare.png'), fullPage: true });
  assert.deepEqual(problems, []);
}

// The dam break at 0.0045 m (98,568 fluid particles), one step: the viewer draws every particle
// of its snapshot (the default view holds up to 100,000), coloured by each colouring in turn.
async function snapshot100k() {
  const svc = await startService();
  const doc = JSON.parse(readFileSync(join(sourceDir, 'engine/cases/dam_break_2d.json'), 'utf8'));
  const sub = await svc.api('/cases', { method: 'POST', body: JSON.stringify({ name: 'big snapshot', ranks: 2, case: doc,
    overrides: { particle_spacing: 0.0045, 'time.end': 0.00001, 'output.snapshot_interval': 1 } }) });
  assert.equal(sub.status, 201, JSON.stringify(sub.body));
  const id = sub.body.id;
  for (let i = 0; ; ++i) {
    const c = await svc.api(`/cases/${id}`);
    if (c.body.state === 'completed') break;
    assert.ok(i < 600 && ['queued', 'running'].includes(c.body.state), JSON.stringify(c.body));
    await new Promise((r) => setTimeout(r, 100));
  }
  const t0 = performance.now();
  const v = (await svc.api(`/cases/${id}/snapshots/particles_00000.h5`)).body;
  log(`view of ${v.n} of ${v.n_total} particles in ${(performance.now() - t0).toFixed(0)} ms`);
  assert.equal(v.n_total, 98568);
  assert.equal(v.n, v.n_total);
  const { page, problems } = await startBrowser();
  await enterToken(page, svc.base, svc.token);
  await page.goto(`${svc.base}/cases/${id}`);
  await page.getByTestId('snapshot-select').selectOption('particles_00000.h5');
  for (const colour of ['pressure', 'speed', 'rank']) {
    await page.getByTestId('snapshot-colour').selectOption(colour);
    const viewer = page.locator(`[data-testid="snapshot-viewer"][data-snapshot="particles_00000.h5"][data-colour="${colour}"]`);
    await viewer.waitFor();
    assert.equal(Number(await viewer.getAttribute('data-points')), v.n);
    log(`${colour}: ${v.n} points drawn in ${await viewer.getAttribute('data-draw-ms')} ms`);
  }
  mkdirSync(outDir, { recursive: true });
  await page.getByTestId('snapshot-viewer').screenshot({ path: join(outDir, 'screenshot-snapshot-100k.png') });
  await zoomPan(page, v.n);
  assert.deepEqual(problems, []);
}

// The viewer's zoom and pan: the wheel zooms about the cursor (the world point under it stays),
// a drag pans by the pointer's travel, + and 0 on the focused canvas zoom and reset, and so does
// the reset button; zoomed in, the points off the drawing are not drawn.
async function zoomPan(page, n) {
  const viewer = page.getByTestId('snapshot-viewer');
  const canvas = viewer.locator('canvas');
  const state = async () => ({ zoom: Number(await viewer.getAttribute('data-zoom')),
    drawn: Number(await viewer.getAttribute('data-points')), loaded: Number(await viewer.getAttribute('data-loaded')), map: JSON.parse(await viewer.getAttribute('data-map')) });
  const world = (m, [mx, my]) => [m.x0 + (mx - 10) / m.scale, m.y0 + (m.height - 10 - my) / m.scale];
  const near = (a, b, what) => assert.ok(Math.abs(a - b) <= 1e-9 * Math.max(1, Math.abs(a)), `${what}: ${a} against ${b}`);
  const base = await state();
  assert.equal(base.zoom, 1);
  assert.equal(base.drawn, n);
  assert.equal(base.loaded, n);
  const box = await canvas.boundingBox();
  // Whole page pixels: a wheel event's clientX/clientY are whole numbers.
  const at = [Math.round(box.x + box.width * 0.3), Math.round(box.y + box.height * 0.6)];
  const cursor = [at[0] - box.x, at[1] - box.y];
  await page.mouse.move(...at);
  await page.mouse.wheel(0, -500);
  await page.waitForFunction(() => Number(document.querySelector('[data-testid="snapshot-viewer"]').dataset.zoom) > 1);
  const zoomed = await state();
  log(`wheel: zoom ×${zoomed.zoom.toFixed(2)}, ${zoomed.drawn} of ${n} points on the drawing`);
  assert.ok(zoomed.map.scale > base.map.scale * 1.5, JSON.stringify(zoomed));
  assert.ok(zoomed.drawn < n && zoomed.loaded === n, `zoomed in, ${zoomed.drawn} of ${zoomed.loaded} points drawn`);
  await viewer.screenshot({ path: join(outDir, 'screenshot-snapshot-zoom.png') });
  const [a, b] = [world(base.map, cursor), world(zoomed.map, cursor)];
  near(b[0], a[0], 'x under the cursor'); near(b[1], a[1], 'y under the cursor');
  // A drag of (−120, +60) px moves the view's origin by (+120, +60) px in world units.
  await page.mouse.down();
  await page.mouse.move(at[0] - 120, at[1] + 60, { steps: 4 });
  await page.mouse.up();
  const panned = await state();
  near(panned.map.x0, zoomed.map.x0 + 120 / zoomed.map.scale, 'x origin after the drag');
  near(panned.map.y0, zoomed.map.y0 + 60 / zoomed.map.scale, 'y origin after the drag');
  await canvas.focus();
  await page.keyboard.press('0');
  const reset = await state();
  assert.equal(reset.zoom, 1);
  assert.deepEqual(reset.map, base.map);
  await page.keyboard.press('+');
  assert.equal((await state()).zoom, 1.5);
  await page.getByTestId('snapshot-reset').click();
  assert.deepEqual((await state()).map, base.map);
}

async function waitState(svc, id, pred, what, ms = 60000) {
  for (const t0 = Date.now(); ;) {
    const c = await svc.api(`/cases/${id}`);
    if (pred(c.body.state)) return c.body;
    assert.ok(Date.now() - t0 < ms, `case ${id} not ${what} in ${ms} ms: ${JSON.stringify(c.body)}`);
    await new Promise((r) => setTimeout(r, 100));
  }
}

// Presses Tab (or Shift+Tab) until `pred(activeElement)` holds, at most `n` times.
async function tabTo(page, pred, what, { back = false, n = 60 } = {}) {
  for (let i = 0; i < n; ++i) {
    await page.keyboard.press(back ? 'Shift+Tab' : 'Tab');
    if (await page.evaluate(pred)) return;
  }
  throw new Error(`Tab never reached ${what}`);
}

// Keyboard only (after the token): the list's rows take the focus, the arrows move it, it stays
// on its row through the list's refresh, Enter opens the case; the case's actions are buttons
// and links in the Tab order: the case JSON in a dialog (Escape closes it and the focus comes
// back), "download all" as a .tar.gz of the case folder, and clone with new overrides, submitted.
async function keyboard() {
  const svc = await startService({ engine: join(sourceDir, 'tests/ui/refusing_engine.sh') });
  const doc = JSON.parse(readFileSync(join(sourceDir, 'engine/cases/dam_break_2d.json'), 'utf8'));
  const ids = [];
  for (const name of ['first', 'second']) {
    const sub = await svc.api('/cases', { method: 'POST', body: JSON.stringify({ name, ranks: 1, case: doc, overrides: { particle_spacing: 0.1 } }) });
    assert.equal(sub.status, 201, JSON.stringify(sub.body));
    ids.push(sub.body.id);
  }
  for (const id of ids) await waitState(svc, id, (s) => s === 'failed', 'failed');
  const { page, problems } = await startBrowser({ downloads: true });
  await enterToken(page, svc.base, svc.token);
  for (const id of ids) await page.locator(`[data-testid="case-list"] tr[data-case-id="${id}"]`).waitFor();
  // The list is newest first: the first row reached by Tab is the second case.
  await tabTo(page, () => document.activeElement?.matches('tr[data-case-id]'), 'a row of the list');
  assert.equal(await page.evaluate(() => document.activeElement.dataset.caseId), String(ids[1]));
  await page.keyboard.press('ArrowDown');
  assert.equal(await page.evaluate(() => document.activeElement.dataset.caseId), String(ids[0]));
  await page.keyboard.press('ArrowUp');
  await page.keyboard.press('ArrowDown');
  // The idle list refreshes every 5 s and redraws its rows: the focus stays where it was.
  const before = await page.locator('[data-testid="case-list"]').locator('..').locator('.muted').first().textContent();
  await page.waitForFunction((b) => document.querySelector('[data-testid="case-list"]').parentElement.querySelector('.muted').textContent !== b, before, { timeout: 12000 });
  assert.equal(await page.evaluate(() => document.activeElement?.dataset?.caseId), String(ids[0]), 'the focus left its row on a refresh');
  await page.keyboard.press('Enter');
  await page.waitForURL(`${svc.base}/cases/${ids[0]}`);
  await page.getByTestId('case-error').waitFor();
  await page.locator('[data-testid="view-case"]:not([disabled])').waitFor();

  // The case JSON, by keyboard, in a dialog; Escape closes it and gives the focus back.
  await tabTo(page, () => document.activeElement?.dataset?.testid === 'view-case', 'the Case JSON button');
  await page.keyboard.press('Enter');
  const dialog = page.getByTestId('case-json');
  await dialog.waitFor();
  const shown = JSON.parse(await dialog.locator('pre').textContent());
  assert.equal(shown.particle_spacing, 0.1);
  assert.equal(await page.evaluate(() => document.activeElement?.dataset?.testid), 'dialog-close');
  await page.screenshot({ path: join(outDir, 'screenshot-case-json.png') });
  await page.keyboard.press('Escape');
  await dialog.waitFor({ state: 'detached' });
  assert.equal(await page.evaluate(() => document.activeElement?.dataset?.testid), 'view-case');

  // Download all: the case folder as one .tar.gz.
  await tabTo(page, () => document.activeElement?.dataset?.testid === 'download-all', 'Download all');
  const [dl] = await Promise.all([page.waitForEvent('download'), page.keyboard.press('Enter')]);
  assert.equal(dl.suggestedFilename(), `case-${ids[0]}.tar.gz`);
  const saved = join(outDir, `download-case-${ids[0]}.tar.gz`);
  await dl.saveAs(saved);
  const listing = execFileSync('tar', ['-tzf', saved], { encoding: 'utf8' }).split('\n').filter(Boolean);
  log(`archive: ${listing.join(' ')}`);
  for (const f of ['case.json', 'stderr.log']) assert.ok(listing.includes(`case-${ids[0]}/${f}`), `${f} not in ${listing}`);
  const inside = JSON.parse(execFileSync('tar', ['-xzOf', saved, `case-${ids[0]}/case.json`], { encoding: 'utf8' }));
  assert.deepEqual(inside, shown);

  // Clone with a new override, by keyboard: the form opens with the focus in its overrides.
  await tabTo(page, () => document.activeElement?.dataset?.testid === 'clone', 'Clone', { back: true });
  await page.keyboard.press('Enter');
  await page.getByTestId('clone-form').waitFor();
  assert.equal(await page.evaluate(() => document.activeElement?.dataset?.testid), 'case-overrides');
  await page.keyboard.press('Control+A');
  await page.keyboard.type('{"time.end": 0.2}');
  await page.keyboard.press('Tab');
  assert.equal(await page.evaluate(() => document.activeElement?.dataset?.testid), 'submit-button');
  await page.keyboard.press('Enter');
  const created = Number((await page.locator('[data-testid="clone-form"] [data-testid="submit-result"] a').textContent()).replace('case ', ''));
  assert.ok(created > ids[1], `clone created ${created}`);
  const clone = (await svc.api(`/cases/${created}`)).body;
  assert.equal(clone.name, 'first (clone)');
  assert.equal(clone.time_end, 0.2);
  await waitState(svc, created, (s) => s === 'failed', 'failed');
  const cloned = (await svc.api(`/cases/${created}/artifacts/case.json`)).body;
  assert.equal(cloned.time.end, 0.2);
  assert.equal(cloned.particle_spacing, 0.1);
  await page.screenshot({ path: join(outDir, 'screenshot-keyboard-clone.png'), fullPage: true });
  assert.deepEqual(problems, []);
}

// A 2-rank run with checkpoints, cancelled by the API: its page offers Resume, which relaunches it
// from the checkpoint (resuming, then running again).
async function resume() {
  const svc = await startService();
  const doc = JSON.parse(readFileSync(join(sourceDir, 'engine/cases/dam_break_2d.json'), 'utf8'));
  const sub = await svc.api('/cases', { method: 'POST', body: JSON.stringify({ name: 'resumable', ranks: 2, case: doc,
    overrides: { particle_spacing: 0.1, 'time.end': 5, 'output.snapshot_interval': 5, 'output.checkpoint_interval': 0.05 } }) });
  assert.equal(sub.status, 201, JSON.stringify(sub.body));
  const id = sub.body.id;
  await waitRunningPast(svc, id, 0.12);
  assert.equal((await svc.api(`/cases/${id}/cancel`, { method: 'POST' })).status < 300, true);
  await waitState(svc, id, (s) => s === 'cancelled', 'cancelled');
  const { page, problems } = await startBrowser();
  await enterToken(page, svc.base, svc.token);
  await page.goto(`${svc.base}/cases/${id}`);
  await page.locator('[data-testid="case-state"]', { hasText: 'cancelled' }).waitFor();
  const button = page.getByTestId('resume');
  await button.waitFor();
  await page.screenshot({ path: join(outDir, 'screenshot-resume.png'), fullPage: true });
  await button.focus();
  await page.keyboard.press('Enter');
  const after = await waitState(svc, id, (s) => s === 'resuming' || s === 'running', 'resumed', 30000);
  log(`after resume: ${after.state}`);
  await page.locator('[data-testid="case-state"]', { hasText: /resuming|running/ }).waitFor({ timeout: 15000 });
  await waitState(svc, id, (s) => s === 'running', 'running again', 30000);
  await page.locator('[data-testid="case-state"]', { hasText: 'running' }).waitFor({ timeout: 15000 });
  await button.waitFor({ state: 'hidden', timeout: 5000 });
  await page.getByTestId('cancel').waitFor({ state: 'visible', timeout: 5000 });
  assert.deepEqual(problems, []);
}

// Solids: a finished run whose case.resolved.json is given two solids (a polygon and a 3D box,
// the keys the engine is getting) is drawn with them in the subdomain layout and the viewer.
async function solids() {
  const svc = await startService();
  const doc = JSON.parse(readFileSync(join(sourceDir, 'engine/cases/dam_break_2d.json'), 'utf8'));
  const sub = await svc.api('/cases', { method: 'POST', body: JSON.stringify({ name: 'with solids', ranks: 2, case: doc,
    overrides: { particle_spacing: 0.1, 'time.end': 0.2, 'output.snapshot_interval': 0.2 } }) });
  assert.equal(sub.status, 201, JSON.stringify(sub.body));
  const id = sub.body.id;
  await waitState(svc, id, (s) => s === 'completed', 'completed');
  const file = join(svc.data, 'cases', String(id), 'case.resolved.json');
  const resolved = JSON.parse(readFileSync(file, 'utf8'));
  resolved.solids = [{ name: 'wedge', vertices: [[3.6, 0], [4.4, 0], [4.0, 0.6]] }];
  resolved.box = { lo: [1.0, 1.8, 0], hi: [1.6, 2.4, 1] };
  writeFileSync(file, JSON.stringify(resolved));
  const { page, problems } = await startBrowser();
  await enterToken(page, svc.base, svc.token);
  await page.goto(`${svc.base}/cases/${id}`);
  await page.locator('[data-testid="layout"][data-ranks="2"][data-solids="2"]').waitFor();
  await page.locator('[data-testid="snapshot-viewer"][data-solids="2"]').waitFor();
  // The wedge and the box are drawn on the canvas: the pixel inside each is the solids' grey.
  // (Above the water at t = 0.2 s: the solids' translucent grey, rgba(90, 90, 90, 0.45), on the
  // canvas' transparent background.)
  const pixel = await page.evaluate(([x, y]) => {
    const box = document.querySelector('[data-testid="snapshot-viewer"]');
    const c = box.querySelector('canvas'), m = JSON.parse(box.dataset.map), dpr = c.width / c.clientWidth;
    const px = (10 + (x - m.x0) * m.scale) * dpr, py = (m.height - 10 - (y - m.y0) * m.scale) * dpr;
    return [...c.getContext('2d').getImageData(Math.round(px), Math.round(py), 1, 1).data];
  }, [4.0, 0.2]);
  log(`pixel at the wedge's centroid: ${pixel}`);
  const [r, g, b] = pixel;
  assert.ok(Math.abs(r - g) < 10 && Math.abs(g - b) < 10 && r > 60 && r < 200 && pixel[3] >= 100, `not the solids' grey: ${pixel}`);
  const boxPixel = await page.evaluate(([x, y]) => {
    const box = document.querySelector('[data-testid="snapshot-viewer"]');
    const c = box.querySelector('canvas'), m = JSON.parse(box.dataset.map), dpr = c.width / c.clientWidth;
    return [...c.getContext('2d').getImageData(Math.round((10 + (x - m.x0) * m.scale) * dpr), Math.round((m.height - 10 - (y - m.y0) * m.scale) * dpr), 1, 1).data];
  }, [1.3, 2.1]);
  assert.ok(Math.abs(boxPixel[0] - boxPixel[2]) < 10 && boxPixel[0] > 60 && boxPixel[0] < 200 && boxPixel[3] >= 100, `the box is not drawn: ${boxPixel}`);
  await page.getByTestId('layout').screenshot({ path: join(outDir, 'screenshot-solids-layout.png') });
  await page.getByTestId('snapshot-viewer').screenshot({ path: join(outDir, 'screenshot-solids-viewer.png') });
  assert.deepEqual(problems, []);
}

// The falling wedge (issue 14): a coarse wedge_entry_2d through the keel's first 12 ms; the case
// view draws its downward velocity and force against Zhao et al. (1996), from /accuracy's curves
// (11 and 12 by-eye readings), and the run's velocity starts at the entry speed.
async function wedge() {
  const svc = await startService();
  const doc = JSON.parse(readFileSync(join(sourceDir, 'engine/cases/wedge_entry_2d.json'), 'utf8'));
  const sub = await svc.api('/cases', { method: 'POST', body: JSON.stringify({ name: 'wedge', ranks: 1, case: doc,
    overrides: { particle_spacing: 0.04, 'time.end': 0.012, 'output.snapshot_interval': 0 } }) });
  assert.equal(sub.status, 201, JSON.stringify(sub.body));
  const id = sub.body.id;
  await waitState(svc, id, (s) => s === 'completed', 'completed', 80000);
  const acc = (await svc.api(`/cases/${id}/accuracy`)).body;
  const names = acc.curves.map((c) => c.name);
  assert.deepEqual(names, ['wedge_velocity', 'wedge_force'], JSON.stringify(names));
  const v = acc.curves[0];
  assert.ok(Math.abs(v.run[0][1] - 6.15) < 0.01, `entry speed ${v.run[0][1]}`);
  const { page, problems } = await startBrowser();
  await enterToken(page, svc.base, svc.token);
  await page.goto(`${svc.base}/cases/${id}`);
  await page.locator('[data-testid="reference-charts"][data-curves="2"]').waitFor();
  const vel = page.locator('[data-testid="curve-wedge_velocity"]');
  const force = page.locator('[data-testid="curve-wedge_force"]');
  await vel.waitFor();
  assert.equal(Number(await vel.getAttribute('data-reference-points')), 11);
  assert.equal(Number(await force.getAttribute('data-reference-points')), 12);
  assert.equal(Number(await force.getAttribute('data-points')), acc.curves[1].run.length);
  assert.ok(acc.curves[1].run.length > 10);
  mkdirSync(outDir, { recursive: true });
  await page.getByTestId('reference-charts').screenshot({ path: join(outDir, 'screenshot-wedge.png') });
  assert.deepEqual(problems, []);
}

let rc = 0;
try {
  const t0 = Date.now();
  if (which === 'case-view') await caseView();
  else if (which === 'bad-case') await badCase();
  else if (which === 'first-load') await firstLoad();
  else if (which === 'failed-case') await failedCase();
  else if (which === 'access') await access();
  else if (which === 'live-gauges') await liveGauges();
  else if (which === 'phone') await phone();
  else if (which === 'cancel') await cancel();
  else if (which === 'compare') await compare();
  else if (which === 'snapshot-100k') await snapshot100k();
  else if (which === 'keyboard') await keyboard();
  else if (which === 'resume') await resume();
  else if (which === 'solids') await solids();
  else if (which === 'wedge') await wedge();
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
