// The sph-service page: case list and submit form at /, the case view at /cases/{id}.
// ES module bundled by build.mjs; charts are Apache ECharts, only the parts registered below.
// The bearer token
// is typed in once and kept in sessionStorage under `sph_token`; it only ever goes into the
// Authorization header, never into a URL.
import * as echarts from 'echarts/core';
import { HeatmapChart, LineChart, ScatterChart } from 'echarts/charts';
import {
  DataZoomComponent, GraphicComponent, GridComponent, LegendComponent, MarkAreaComponent,
  TitleComponent, TooltipComponent, VisualMapComponent,
} from 'echarts/components';
import { CanvasRenderer } from 'echarts/renderers';

echarts.use([HeatmapChart, LineChart, ScatterChart, DataZoomComponent, GraphicComponent, GridComponent,
  LegendComponent, MarkAreaComponent, TitleComponent, TooltipComponent, VisualMapComponent, CanvasRenderer]);

const TOKEN_KEY = 'sph_token';
const METRICS = [
  ['sph_time', 'SPH time (s)'],
  ['sph_cpu', 'CPU time (s)'],
  ['comm_time', 'communication time (s)'],
  ['n_fluid', 'fluid particles'],
  ['n_total', 'all particles'],
];
const HEATMAP_BINS = 200;
// Viridis (matplotlib's perceptually uniform map, readable with colour blindness), 9 stops.
const VIRIDIS = ['#440154', '#472d7b', '#3b528b', '#2c728e', '#21918c', '#28ae80', '#5ec962', '#addc30', '#fde725'];
// Gauge kinds (engine/io/case.cpp) and their quantity: one panel, one axis, one unit each.
const GAUGE_QUANTITY = {
  pressure: { label: 'pressure', unit: 'Pa' },
  elevation: { label: 'free-surface elevation', unit: 'm' },
  kinetic_energy: { label: 'kinetic energy', unit: 'J' },
  front: { label: 'front position', unit: 'm' },
};
const narrow = (el) => el.clientWidth < 560;
// Zoom with the wheel or a pinch, pan by dragging, and a slider under the x axis.
const zoomX = (xAxisIndex = 0) => [
  { type: 'inside', xAxisIndex, filterMode: 'none' },
  { type: 'slider', xAxisIndex, filterMode: 'none', height: 16, bottom: 4, showDetail: false },
];
const ACTIVE = new Set(['queued', 'running', 'resuming']);
const RESUMABLE = new Set(['failed', 'cancelled', 'interrupted']);
const FAILED = new Set(['failed', 'unstable', 'interrupted']);

const app = document.getElementById('app');
const banner = document.getElementById('banner');
let view = null; // the current view's cleanup (timers, charts)

// ------------------------------------------------------------------ token and API

const token = () => sessionStorage.getItem(TOKEN_KEY) || '';

function showTokenState() {
  const has = token() !== '';
  document.getElementById('token-form').hidden = has;
  document.getElementById('token-state').hidden = !has;
}

class ApiError extends Error {
  constructor(status, problem) {
    super(problem?.detail || problem?.title || `the service answered HTTP ${status}`);
    this.status = status;
    this.problem = problem;
  }
}

async function api(path, options = {}) {
  const headers = { Accept: 'application/json', ...(options.headers || {}) };
  headers.Authorization = `Bearer ${token()}`;
  const res = await fetch(`/api/v1${path}`, { ...options, headers });
  if (res.status === 401) {
    sessionStorage.removeItem(TOKEN_KEY);
    showTokenState();
    say('The service refused the token: enter it again (the file DATA/token on the service host). The page stopped refreshing.');
  }
  const type = res.headers.get('Content-Type') || '';
  // A problem+json answer is shown by its title and detail; any other error body (a proxy's
  // HTML page, plain text) is not shown raw.
  const body = type.includes('json') ? await res.json().catch(() => null) : await res.text();
  if (!res.ok) throw new ApiError(res.status, body && typeof body === 'object' ? body : null);
  return body;
}

// 128 random bits as hex (crypto.randomUUID needs a secure context; plain http to a host is not).
function newKey() {
  return Array.from(crypto.getRandomValues(new Uint8Array(16)), (b) => b.toString(16).padStart(2, '0')).join('');
}

function say(text) {
  banner.textContent = text || '';
  banner.hidden = !text;
}

// ------------------------------------------------------------------ small DOM helpers

function h(tag, attrs = {}, ...children) {
  const el = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (v === undefined || v === null || v === false) continue;
    if (k.startsWith('on')) el.addEventListener(k.slice(2), v);
    else if (k === 'text') el.textContent = v;
    else el.setAttribute(k, v === true ? '' : String(v));
  }
  for (const c of children.flat()) if (c !== null && c !== undefined) el.append(c);
  return el;
}

const fmt = (x, digits = 3) => (x === null || x === undefined || !isFinite(x) ? '–' : Number(x).toPrecision(digits));

function duration(seconds) {
  if (seconds === null || !isFinite(seconds)) return '–';
  if (seconds < 60) return `${seconds.toFixed(1)} s`;
  const m = Math.floor(seconds / 60), s = Math.round(seconds % 60);
  if (m < 60) return `${m} min ${s} s`;
  return `${Math.floor(m / 60)} h ${m % 60} min`;
}

function wallTime(c) {
  if (!c.started_at) return null;
  const end = c.ended_at ? Date.parse(c.ended_at) : Date.now();
  return Math.max(0, (end - Date.parse(c.started_at)) / 1000);
}

// The engine's problems in a stderr tail: "sph-engine: invalid case:" then one
// "  /json/path: message" line per problem (engine/app/main.cpp).
function engineProblems(tail) {
  const out = [];
  for (const line of (tail || '').split('\n')) {
    const m = line.match(/^\s+((?:\/[^\s:]*)+|\(root\)):\s(.*)$/);
    if (m) out.push({ path: m[1], message: m[2] });
  }
  return out;
}

function caseError(record) {
  const problems = engineProblems(record.stderr_tail);
  const box = h('section', { class: 'case-error', 'data-testid': 'case-error', role: 'alert' },
    h('h2', { text: `Why the case ${record.state === 'unstable' ? 'went unstable' : record.state === 'interrupted' ? 'was interrupted' : 'failed'}` }),
    h('p', { class: 'reason-text', text: record.reason || `no reason recorded (exit code ${record.exit_code ?? '–'})` }));
  if (problems.length)
    box.append(h('ul', { class: 'errors' }, ...problems.map((p) =>
      h('li', { 'data-path': p.path }, h('code', { text: p.path }), ` ${p.message}`))));
  if (record.stderr_tail)
    box.append(h('details', { open: problems.length ? null : true }, h('summary', { text: 'engine stderr (last 4 KiB)' }),
      h('pre', { class: 'stderr', text: record.stderr_tail })));
  return box;
}

function stateBadge(state) {
  return h('span', { class: `state state-${state}`, 'data-testid': 'case-state', text: state });
}

function link(href, text, attrs = {}) {
  return h('a', { href, 'data-link': true, ...attrs, text });
}

// A file of the API fetched with the token and handed to the browser as a download (the token
// never goes into a URL, so a plain link to the API would be refused).
async function download(href, name) {
  const res = await fetch(href, { headers: { Authorization: `Bearer ${token()}` } });
  if (!res.ok) throw new Error(`${name}: HTTP ${res.status}`);
  const url = URL.createObjectURL(await res.blob());
  const dl = h('a', { href: url, download: name });
  document.body.append(dl); dl.click(); dl.remove();
  setTimeout(() => URL.revokeObjectURL(url), 10000);
}

// A link to an API file: a real address (copyable, shown on hover), opened by download().
function apiLink(href, name, text, attrs = {}) {
  return h('a', { href, ...attrs, text, onclick: (ev) => { ev.preventDefault(); download(href, name).catch((e) => say(e.message)); } });
}

// A modal dialog showing JSON (the case, the resolved case): Escape or the close button closes
// it and gives the focus back to what opened it.
function showJson(title, value, testid) {
  const opener = document.activeElement;
  const close = h('button', { type: 'button', text: 'Close', 'data-testid': 'dialog-close' });
  const dlg = h('dialog', { class: 'json', 'aria-label': title, 'data-testid': testid },
    h('div', { class: 'toolbar' }, h('h2', { text: title }), close),
    h('pre', { tabindex: 0, text: JSON.stringify(value, null, 2) }));
  close.addEventListener('click', () => dlg.close());
  dlg.addEventListener('close', () => { dlg.remove(); if (opener && opener.focus) opener.focus(); });
  document.body.append(dlg);
  dlg.showModal();
  close.focus();
  return dlg;
}

// A chart with nothing to show: a line of text and no axes (no made-up 0-1 scale).
function emptyChart(chart, text) {
  chart.setOption({ xAxis: [], yAxis: [], series: [], dataZoom: [], visualMap: [], legend: [],
    graphic: [{ type: 'text', left: 'center', top: 'middle', style: { text, fill: '#777', fontSize: 14 } }] }, true);
}

// Solids of a resolved case, in the x-y plane: "solids" polygons [{name, vertices: [[x, y], ...]}]
// and the 3D "box" {lo, hi} (its x-y projection).
function solidsOf(doc) {
  const out = [];
  for (const [i, s] of (Array.isArray(doc?.solids) ? doc.solids : []).entries())
    if (Array.isArray(s?.vertices) && s.vertices.length >= 3) out.push({ name: s.name || `solid ${i}`, vertices: s.vertices.map((v) => [Number(v[0]), Number(v[1])]) });
  const b = doc?.box;
  if (b && Array.isArray(b.lo) && Array.isArray(b.hi))
    out.push({ name: b.name || 'box', vertices: [[b.lo[0], b.lo[1]], [b.hi[0], b.lo[1]], [b.hi[0], b.hi[1]], [b.lo[0], b.hi[1]]] });
  return out;
}

// A timer that runs `fn` now and then every `ms` (a number, or a function giving it) while
// `again()` says so; stopped by the view. An answer that polling cannot change (401: the token
// is wrong; a 403 or 404 that `fn` marked `final`, e.g. no such case) stops it for good, with
// `fatal(e)`'s message; any other
// failure (the service restarting, the network) is shown and retried, backing off to 30 s.
function poller(fn, ms, again, fatal = (e) => e.message) {
  let timer = null, stopped = false, failures = 0, running = false, kicked = false;
  const interval = () => (typeof ms === 'function' ? ms() : ms);
  const tick = async () => {
    timer = null;
    running = true;
    kicked = false;
    let wait = interval();
    try {
      await fn();
      if (failures) say('');
      failures = 0;
    } catch (e) {
      if (stopped) { running = false; return; }
      if (e instanceof ApiError && (e.status === 401 || (e.final && [403, 404].includes(e.status)))) {
        stopped = true;
        running = false;
        if (e.status !== 401) say(fatal(e));
        return;
      }
      failures += 1;
      wait = Math.min(30000, interval() * 2 ** Math.min(failures, 4));
      say(`${e instanceof ApiError ? e.message : `cannot reach the service (${e.message})`}; trying again in ${Math.round(wait / 1000)} s`);
    }
    running = false;
    // A kick during this tick (an action changed the case after this tick read it) asks again
    // now, even when this tick's answer said there was nothing more to poll for.
    if (!stopped && kicked) timer = setTimeout(tick, 0);
    else if (!stopped && again()) timer = setTimeout(tick, wait);
  };
  tick();
  return {
    stop() { stopped = true; if (timer) clearTimeout(timer); },
    // Now rather than at the next tick (a tick in flight has no timer and will set one).
    // A poll that had stopped asking (again() was false: the case had ended) starts again too.
    kick() { if (stopped) return; if (timer) { clearTimeout(timer); tick(); } else if (!running) tick(); else kicked = true; },
    get stopped() { return stopped; },
  };
}

// ------------------------------------------------------------------ routing

function route() {
  if (view) view();
  view = null;
  say('');
  app.replaceChildren();
  showTokenState();
  if (!token()) {
    app.append(h('section', {}, h('h2', { text: 'Token' }),
      h('p', { text: 'Enter the service token above (the file DATA/token, printed when sph-service starts). It is kept in this tab only.' })));
    return;
  }
  const m = location.pathname.match(/^\/cases\/(\d+)$/);
  if (location.pathname === '/compare') {
    const ids = (new URLSearchParams(location.search).get('cases') || '').split(',').map(Number).filter((x) => Number.isInteger(x) && x > 0);
    view = compareView([...new Set(ids)]);
  } else view = m ? caseView(Number(m[1])) : listView();
}

document.addEventListener('click', (ev) => {
  const a = ev.target.closest('a[data-link]');
  if (!a || ev.ctrlKey || ev.metaKey || ev.shiftKey || ev.button !== 0) return;
  ev.preventDefault();
  if (a.getAttribute('href') !== location.pathname + location.search) history.pushState(null, '', a.getAttribute('href'));
  route();
});
window.addEventListener('popstate', route);

document.getElementById('token-form').addEventListener('submit', (ev) => {
  ev.preventDefault();
  const input = document.getElementById('token-input');
  const t = input.value.trim();
  if (!t) return;
  sessionStorage.setItem(TOKEN_KEY, t);
  input.value = '';
  route();
});
document.getElementById('token-forget').addEventListener('click', () => {
  sessionStorage.removeItem(TOKEN_KEY);
  route();
});

// ------------------------------------------------------------------ case list and submit form

function listView() {
  const body = h('tbody');
  const table = h('table', { 'data-testid': 'case-list' },
    h('thead', {}, h('tr', {}, h('th', { class: 'col-pick', 'aria-label': 'pick to compare' }),
      ...['id', 'name', 'state', 'ranks', 'progress', 'wall time'].map((t) => h('th', { text: t, class: `col-${t.replace(' ', '-')}` })))),
    body);
  const updated = h('span', { class: 'muted' });
  const picked = new Set();
  const compareLink = h('a', { 'data-link': true, 'data-testid': 'compare-link', class: 'button', hidden: true });
  const showCompare = () => {
    const ids = [...picked].sort((a, b) => a - b);
    compareLink.hidden = ids.length < 2;
    compareLink.setAttribute('href', `/compare?cases=${ids.join(',')}`);
    compareLink.textContent = `Compare ${ids.length} cases`;
  };
  const open = (cid) => { history.pushState(null, '', `/cases/${cid}`); route(); };
  // Keyboard: Enter opens the focused row's case, arrows and Home/End move between rows, Space
  // picks it for comparison. Keys inside the row's checkbox or link keep their own meaning.
  const rowKey = (ev, cid) => {
    if (ev.target !== ev.currentTarget) return;
    const rows = [...body.querySelectorAll('tr[data-case-id]')];
    const i = rows.indexOf(ev.currentTarget);
    const go = { ArrowDown: i + 1, ArrowUp: i - 1, Home: 0, End: rows.length - 1 }[ev.key];
    if (ev.key === 'Enter') { ev.preventDefault(); open(cid); } else if (go !== undefined) {
      ev.preventDefault();
      rows[Math.max(0, Math.min(rows.length - 1, go))]?.focus();
    } else if (ev.key === ' ') {
      ev.preventDefault();
      const box = ev.currentTarget.querySelector('input[type=checkbox]');
      box.checked = !box.checked;
      box.dispatchEvent(new Event('change'));
    }
  };
  const form = submitForm(() => poll.kick());
  app.append(h('div', { class: 'two' },
    h('section', {}, h('div', { class: 'toolbar' }, h('h2', { text: 'Cases' }), updated, compareLink), table),
    form));
  let active = true;
  const poll = poller(async () => {
    const list = await api('/cases?limit=100');
    const items = [...list.items].sort((a, b) => b.id - a.id);
    active = items.some((c) => ACTIVE.has(c.state));
    // The list is redrawn on each refresh: the focus stays on the same row (or its checkbox).
    const had = document.activeElement, hadRow = had?.closest?.('tr[data-case-id]');
    const focusId = hadRow && body.contains(hadRow) ? hadRow.dataset.caseId : null;
    const focusPart = focusId ? (had.matches('input') ? 'input' : had.matches('a') ? 'a' : 'row') : null;
    body.replaceChildren(...items.map((c) => h('tr', {
      'data-case-id': c.id, tabindex: 0, class: 'row-link',
      'aria-label': `case ${c.id}, ${c.name || 'unnamed'}, ${c.state}, ${Math.round(c.progress * 100)} %: Enter opens it`,
      onkeydown: (ev) => rowKey(ev, c.id),
      ondblclick: (ev) => { if (!ev.target.closest('a, input')) open(c.id); },
    },
      h('td', { class: 'col-pick' }, h('input', { type: 'checkbox', 'data-testid': 'compare-pick', 'aria-label': `compare case ${c.id}`,
        checked: picked.has(c.id), onchange: (ev) => { if (ev.target.checked) picked.add(c.id); else picked.delete(c.id); showCompare(); } })),
      h('td', { text: c.id }),
      h('td', {}, link(`/cases/${c.id}`, c.name || `case ${c.id}`)),
      h('td', {}, stateBadge(c.state),
        FAILED.has(c.state) && c.reason ? h('div', { class: 'reason', 'data-testid': 'case-reason', title: c.reason, text: c.reason }) : null),
      h('td', { class: 'col-ranks', text: c.ranks }),
      h('td', { class: 'col-progress' }, h('progress', { max: 1, value: c.progress, 'aria-label': `progress of case ${c.id}` }), ` ${Math.round(c.progress * 100)} %`),
      h('td', { class: 'col-wall-time', text: duration(wallTime(c)) }))));
    if (!items.length) body.append(h('tr', {}, h('td', { colspan: 7, class: 'muted', text: 'no cases yet' })));
    if (focusId) {
      const row = body.querySelector(`tr[data-case-id="${focusId}"]`);
      const el = row && (focusPart === 'row' ? row : row.querySelector(focusPart));
      if (el) el.focus({ preventScroll: true });
    }
    updated.textContent = `updated ${new Date().toLocaleTimeString()} · refreshing every ${active ? 2 : 5} s`;
  }, () => (active ? 2000 : 5000), () => true);
  return () => poll.stop();
}

// The submit form; `prefill` ({ text, name, ranks, overrides, title }) makes it the clone form of
// a case view: its case JSON, name and ranks filled in, the overrides to edit.
function submitForm(onSubmitted, prefill = null) {
  const errors = h('ul', { class: 'errors', 'data-testid': 'submit-errors', 'aria-live': 'polite' });
  const result = h('p', { 'data-testid': 'submit-result' });
  const file = h('input', { type: 'file', name: 'case-file', accept: '.json,application/json', 'data-testid': 'case-file' });
  const pasted = h('textarea', { name: 'case-text', placeholder: 'or paste the case JSON here', 'data-testid': 'case-text', 'aria-label': 'case JSON' });
  const name = h('input', { name: 'name', placeholder: 'optional', 'data-testid': 'case-name' });
  const ranks = h('input', { name: 'ranks', type: 'number', min: 1, value: 1, 'data-testid': 'case-ranks' });
  const overrides = h('textarea', { name: 'overrides', placeholder: '{"time.end": 0.5}', 'data-testid': 'case-overrides' });
  if (prefill) {
    pasted.value = prefill.text ?? '';
    name.value = prefill.name ?? '';
    ranks.value = String(prefill.ranks ?? 1);
    overrides.value = prefill.overrides ?? '';
    pasted.classList.add('tall');
  }
  const showErrors = (list) => errors.replaceChildren(...list.map((e) =>
    h('li', { 'data-path': e.path }, h('code', { text: e.path || '/' }), ` ${e.message}`)));
  // The second click of a double click (detail 2) is not a second submission, even when the
  // first one's answer came back between the two clicks and the button was enabled again.
  const button = h('button', {
    type: 'submit', 'data-testid': 'submit-button', text: 'Submit',
    onclick: (ev) => { if (ev.detail > 1) ev.preventDefault(); },
  });
  let sending = false, pending = null;
  const parse = (text, what) => {
    try { return JSON.parse(text); } catch (e) { throw { path: what, message: `not JSON: ${e.message}` }; }
  };
  const form = h('form', {
    class: 'submit', 'data-testid': 'submit-form',
    onsubmit: async (ev) => {
      ev.preventDefault();
      if (sending) return;
      sending = true;
      button.disabled = true;
      try { await send(); } finally { sending = false; button.disabled = false; }
    },
  },
  h('h2', { text: prefill?.title ?? 'Submit a case' }),
  prefill ? null : h('label', {}, 'Case file ', file),
  prefill ? h('label', { class: 'block' }, 'Case JSON (as the service stored it, overrides applied)', pasted) : pasted,
  h('label', {}, 'Name ', name),
  h('label', {}, 'Ranks ', ranks),
  h('label', {}, 'Overrides (JSON object of dotted keys)', overrides),
  button,
  errors, result);
  // One submission, one Idempotency-Key: a double click is one click (the button is disabled
  // while sending), and a retry after a lost answer (a network error, the same body) reuses the
  // key, so the service answers with the case it already queued instead of queueing another.
  async function send() {
    showErrors([]);
    result.textContent = '';
    let body;
    try {
      const text = !prefill && file.files.length ? await file.files[0].text() : pasted.value;
      if (!text.trim()) throw { path: 'case file', message: 'choose a case file or paste one' };
      body = { case: parse(text, 'case file'), ranks: Number(ranks.value) };
      if (name.value.trim()) body.name = name.value.trim();
      else if (file.files.length) body.name = file.files[0].name.replace(/\.json$/, '');
      if (overrides.value.trim()) body.overrides = parse(overrides.value, 'overrides');
    } catch (e) {
      showErrors([e.path ? e : { path: '', message: String(e) }]);
      return;
    }
    const text = JSON.stringify(body);
    if (!pending || pending.text !== text) pending = { text, key: newKey() };
    try {
      const created = await api('/cases', {
        method: 'POST', body: text, headers: { 'Content-Type': 'application/json', 'Idempotency-Key': pending.key },
      });
      pending = null;
      result.replaceChildren(h('span', { class: 'ok', text: 'Submitted: ' }), link(`/cases/${created.id}`, `case ${created.id}`));
      onSubmitted(created);
    } catch (e) {
      if (e instanceof ApiError) pending = null;
      const list = e.problem?.errors?.length ? e.problem.errors : [{ path: '', message: e.message }];
      showErrors(list);
    }
  }
  return h('section', { 'data-testid': prefill ? 'clone-form' : null }, form);
}

// ------------------------------------------------------------------ case view

function chartIn(el) {
  const chart = echarts.init(el, null, { renderer: 'canvas' });
  const ro = new ResizeObserver(() => chart.resize());
  ro.observe(el);
  return { chart, dispose() { ro.disconnect(); chart.dispose(); } };
}

function caseView(id) {
  const charts = [];
  const mk = (attrs) => {
    const el = h('div', { class: 'chart', role: 'img', ...attrs });
    return { el, c: null, get chart() { if (!this.c) { this.c = chartIn(el); charts.push(this.c); } return this.c.chart; } };
  };
  const title = h('h2', { text: `case ${id}` });
  const info = h('p', { class: 'muted' });
  const metricSelect = h('select', { 'data-testid': 'metric-select' },
    ...METRICS.map(([v, label]) => h('option', { value: v, text: label })));
  const aggSelect = h('select', { 'data-testid': 'agg-select' },
    h('option', { value: 'mean', text: 'mean over the bin' }), h('option', { value: 'max', text: 'maximum over the bin' }));
  const heatNote = h('p', { class: 'muted', 'data-testid': 'heatmap-note' });
  // A time window served by the API (/heatmap?from=&to=): its bins cover the window alone.
  const heatFrom = h('input', { type: 'number', step: 'any', min: 0, placeholder: 'start', 'data-testid': 'heat-from', 'aria-label': 'heat map from (s)', class: 'num' });
  const heatTo = h('input', { type: 'number', step: 'any', min: 0, placeholder: 'end', 'data-testid': 'heat-to', 'aria-label': 'heat map to (s)', class: 'num' });
  const heat = mk({ 'data-testid': 'heatmap', 'data-ranks': 0, 'data-bins': 0, class: 'chart tall', 'aria-label': 'per-rank heat map over simulated time' });
  const particles = mk({ 'data-testid': 'particles', 'aria-label': 'fluid particles per rank over simulated time' });
  const steps = mk({ 'data-testid': 'steps-chart', 'aria-label': 'per-step wall time and imbalance E_max' });
  const front = mk({ 'data-testid': 'front-chart', 'aria-label': 'front position against Martin and Moyce 1952' });
  const gauges = mk({ 'data-testid': 'gauges-chart', 'aria-label': 'gauges over time, one panel per quantity' });
  const layout = mk({ 'data-testid': 'layout', class: 'chart tall', 'aria-label': 'subdomain layout with the tank and solids, to scale' });
  const layoutSlider = h('input', { type: 'range', min: 0, max: 1, step: 'any', value: 1, 'data-testid': 'layout-time', 'aria-label': 'layout at simulated time' });
  const layoutLabel = h('span', { class: 'muted' });
  const artifacts = h('ul', { 'data-testid': 'artifacts' });
  const frontNote = h('p', { class: 'muted' });
  // /accuracy's other curves (a falling wedge's velocity and force against Zhao et al. 1996):
  // one chart each, made when a curve first appears.
  const curveCharts = new Map();
  const curvesBox = h('div', { class: 'grid', 'data-testid': 'reference-charts', 'data-curves': 0 });
  const curvesSection = h('section', { hidden: true }, h('h2', { text: 'Against the references' }), curvesBox);

  const errorSlot = h('div');
  const viewer = snapshotViewer(id, () => caseDoc);
  const summaryBox = h('section', { 'data-testid': 'summary', 'aria-label': 'summary' }, h('h2', { text: 'Summary' }));
  const cancelButton = h('button', { type: 'button', 'data-testid': 'cancel', hidden: true, text: 'Cancel run',
    onclick: async () => {
      cancelButton.disabled = true;
      cancelButton.textContent = 'Cancelling…';
      try {
        await api(`/cases/${id}/cancel`, { method: 'POST' });
        poll.kick();
      } catch (e) {
        say(`Cancel: ${e.message}`);
        cancelButton.disabled = false;
        cancelButton.textContent = 'Cancel run';
      }
    } });
  // Resume from the last checkpoint (POST /resume: 202, or 409 naming why not).
  const resumeButton = h('button', { type: 'button', 'data-testid': 'resume', hidden: true, text: 'Resume from checkpoint',
    onclick: async () => {
      resumeButton.disabled = true;
      try {
        await api(`/cases/${id}/resume`, { method: 'POST' });
        poll.kick();
      } catch (e) {
        say(`Resume: ${e.problem?.title ?? ''}${e.problem?.detail ? `: ${e.problem.detail}` : e.problem ? '' : e.message}`);
      } finally { resumeButton.disabled = false; }
    } });
  const cloneSlot = h('div');
  const cloneButton = h('button', { type: 'button', 'data-testid': 'clone', text: 'Clone / resubmit…', 'aria-expanded': 'false', disabled: true,
    onclick: () => {
      if (cloneSlot.firstChild) { cloneSlot.replaceChildren(); cloneButton.setAttribute('aria-expanded', 'false'); return; }
      const form = submitForm((created) => { form.querySelector('[data-testid="submit-result"]')?.scrollIntoView?.({ block: 'nearest' }); }, {
        title: `Clone case ${id}: edit the overrides (or the case) and submit`,
        text: JSON.stringify(submittedDoc, null, 2), name: `${record?.name || `case ${id}`} (clone)`,
        ranks: record?.ranks ?? 1, overrides: '{}',
      });
      cloneSlot.replaceChildren(form);
      cloneButton.setAttribute('aria-expanded', 'true');
      form.querySelector('[data-testid="case-overrides"]').focus();
    } });
  const caseJsonButton = h('button', { type: 'button', 'data-testid': 'view-case', text: 'Case JSON', disabled: true,
    onclick: () => showJson(`Case ${id}: case.json (as submitted, overrides applied)`, submittedDoc, 'case-json') });
  const resolvedButton = h('button', { type: 'button', 'data-testid': 'view-resolved', text: 'Resolved case', disabled: true,
    title: 'written by the engine when the run starts',
    onclick: () => showJson(`Case ${id}: case.resolved.json (every default filled in)`, resolvedDoc, 'resolved-json') });
  const downloadAll = apiLink(`/api/v1/cases/${id}/archive`, `case-${id}.tar.gz`, 'Download all (.tar.gz)',
    { class: 'button', 'data-testid': 'download-all' });
  const actions = h('div', { class: 'actions', role: 'toolbar', 'aria-label': 'case actions' },
    cancelButton, resumeButton, cloneButton, caseJsonButton, resolvedButton, downloadAll);
  const charted = h('div', { class: 'charted' });
  app.append(
    h('p', {}, link('/', '← all cases')),
    h('section', {}, h('div', { class: 'toolbar' }, title, actions), info),
    cloneSlot, errorSlot, summaryBox, charted);
  charted.append(
    h('section', {}, h('div', { class: 'toolbar' }, h('h2', { text: 'Per-rank heat map over simulated time' }),
      h('label', {}, 'metric ', metricSelect), h('label', {}, 'cell ', aggSelect),
      h('span', {}, 't from ', heatFrom, ' to ', heatTo, ' s')), heat.el, heatNote),
    h('div', { class: 'grid' },
      h('section', {}, h('h2', { text: 'Particles per rank' }), particles.el),
      h('section', {}, h('h2', { text: 'Per-step wall time and imbalance E_max' }), steps.el),
      h('section', {}, h('h2', { text: 'Front gauge against Martin & Moyce (1952)' }), front.el, frontNote),
      h('section', {}, h('h2', { text: 'Gauges' }), gauges.el)),
    curvesSection,
    h('section', {}, h('div', { class: 'toolbar' }, h('h2', { text: 'Subdomain layout' }),
      h('label', {}, 'time ', layoutSlider), layoutLabel), layout.el),
    viewer.section,
    h('section', {}, h('h2', { text: 'Artifacts' }), artifacts));

  let record = null, caseDoc = null, submittedDoc = null, resolvedDoc = null, tRange = [0, 0], layoutFollowsEnd = true, heatRequests = 0;
  const active = () => !record || ACTIVE.has(record.state);

  async function loadHeatmap() {
    const metric = metricSelect.value, agg = aggSelect.value;
    const span = [['from', heatFrom.value], ['to', heatTo.value]].filter(([, v]) => v !== '' && isFinite(Number(v)))
      .map(([k, v]) => `&${k}=${encodeURIComponent(Number(v))}`).join('');
    const mine = ++heatRequests;
    const m = await api(`/cases/${id}/heatmap?metric=${metric}&bins=${HEATMAP_BINS}&agg=${agg}${span}`);
    if (mine !== heatRequests) return; // a later choice (metric, cell, window) is on its way
    heat.el.dataset.window = span;
    const label = METRICS.find(([v]) => v === metric)[1];
    const data = [];
    let lo = Infinity, hi = -Infinity;
    m.values.forEach((row, b) => row.forEach((v, r) => {
      if (v === null) return;
      data.push([b, r, v]);
      lo = Math.min(lo, v); hi = Math.max(hi, v);
    }));
    const small = narrow(heat.el);
    const per = metric.startsWith('n_') ? 'at each step' : 'per step';
    heatNote.textContent = `Each cell: one rank (row) over one bin of simulated time (column); its colour is the ` +
      `${agg === 'max' ? 'maximum' : 'mean'} of the rank's ${label} ${per} over the steps in that bin` +
      (m.t.length > 1 ? ` (bins of ${fmt(m.t[1] - m.t[0])} s).` : '.') + ' Blank: no step in the bin.';
    if (!data.length) emptyChart(heat.chart, active() ? 'no telemetry yet' : 'no telemetry in this window');
    else heat.chart.setOption({
      animation: false,
      tooltip: { formatter: (p) => `rank ${p.value[1]}, t = ${fmt(m.t[p.value[0]])} s<br>${agg} ${label}: ${fmt(p.value[2], 4)}` },
      grid: small ? { left: 40, right: 12, top: 10, bottom: 110 } : { left: 60, right: 130, top: 20, bottom: 70 },
      xAxis: { type: 'category', name: 'simulated time (s)', nameLocation: 'middle', nameGap: 26,
        data: m.t.map((t) => fmt(t, 3)) },
      yAxis: { type: 'category', name: 'rank', data: Array.from({ length: m.ranks }, (_, r) => String(r)) },
      dataZoom: zoomX(),
      visualMap: {
        show: data.length > 0, min: data.length ? lo : 0, max: !data.length ? 1 : hi === lo ? lo + 1 : hi,
        calculable: true, formatter: (v) => fmt(v, 3), text: [label, ''], inRange: { color: VIRIDIS },
        ...(small ? { orient: 'horizontal', left: 'center', bottom: 36, itemHeight: 140 } : { orient: 'vertical', right: 10, top: 'center' }),
      },
      series: [{ type: 'heatmap', name: label, data, progressive: 0 }],
      graphic: data.length ? [] : [{ type: 'text', left: 'center', top: 'middle', style: { text: 'no telemetry yet', fill: '#999' } }],
    }, true);
    heat.el.dataset.ranks = String(m.ranks);
    heat.el.dataset.bins = String(m.bins);
    heat.el.dataset.metric = m.metric;
    heat.el.dataset.agg = agg;
    const g = small ? { left: 40, right: 12 } : { left: 60, right: 130 };
    heat.el.dataset.plotWidth = String(heat.el.clientWidth - g.left - g.right);
    if (m.t.length && !span) tRange = [m.t[0], m.t_end[m.t_end.length - 1] ?? m.t[m.t.length - 1]];
  }

  async function loadParticles() {
    const m = await api(`/cases/${id}/heatmap?metric=n_fluid&bins=${HEATMAP_BINS}`);
    if (!m.t.length) { emptyChart(particles.chart, 'no telemetry yet'); return; }
    particles.chart.setOption({
      animation: false,
      tooltip: { trigger: 'axis' },
      legend: { type: 'scroll', top: 0 },
      grid: { left: 60, right: 20, top: 30, bottom: 62 },
      xAxis: { type: 'value', name: 'simulated time (s)', nameLocation: 'middle', nameGap: 24 },
      yAxis: { type: 'value', name: 'fluid particles', scale: true },
      dataZoom: zoomX(),
      series: Array.from({ length: m.ranks }, (_, r) => ({
        type: 'line', name: `rank ${r}`, showSymbol: false,
        data: m.t.map((t, b) => [t, m.values[b][r]]),
      })),
    }, true);
  }

  async function loadSteps() {
    const s = await api(`/cases/${id}/steps?bins=500`);
    if (!s.t.length) { emptyChart(steps.chart, 'no telemetry yet'); return; }
    steps.chart.setOption({
      animation: false,
      tooltip: { trigger: 'axis' },
      legend: { top: 0 },
      grid: { left: 60, right: 60, top: 30, bottom: 62 },
      xAxis: { type: 'value', name: 'simulated time (s)', nameLocation: 'middle', nameGap: 24 },
      yAxis: [{ type: 'value', name: 'wall time (s)' }, { type: 'value', name: 'E_max' }],
      dataZoom: zoomX(),
      series: [
        { type: 'line', name: 'wall time per step', showSymbol: false, data: s.t.map((t, i) => [t, s.wall_time[i]]) },
        { type: 'line', name: 'E_max', yAxisIndex: 1, showSymbol: false, data: s.t.map((t, i) => [t, s.e_max[i]]) },
      ],
    }, true);
  }

  async function loadGauges() {
    const g = await api(`/cases/${id}/gauges?max_points=2000`);
    gauges.el.dataset.rows = String(g.t.length);
    const kindOf = Object.fromEntries((caseDoc?.gauges ?? []).map((x) => [x.name, x.kind]));
    // A gauge with no value yet (a run-up line still dry) gets no panel with a made-up scale.
    const others = g.names.filter((n) => kindOf[n] !== 'front' && n !== 'front' && g.series[n].some((v) => v !== null));
    // One panel per quantity, stacked, each with its own y axis and unit; x (time) is shared.
    const kinds = [...new Set(others.map((n) => kindOf[n] ?? 'other'))];
    const panelH = 150, top0 = 58, gap = 52;
    const height = top0 + kinds.length * (panelH + gap) + 40;
    gauges.el.style.height = `${Math.max(200, height)}px`;
    gauges.chart.resize();
    const q = (k) => GAUGE_QUANTITY[k] ?? { label: k, unit: '' };
    const unitOf = (k) => (k === 'kinetic_energy' && caseDoc?.dimension === 2 ? 'J/m' : q(k).unit);
    const xIdx = kinds.map((_, i) => i);
    gauges.chart.setOption({
      animation: false,
      tooltip: { trigger: 'axis' },
      axisPointer: { link: [{ xAxisIndex: 'all' }] },
      legend: { type: 'scroll', top: 0 },
      grid: kinds.map((_, i) => ({ left: 70, right: 20, top: top0 + i * (panelH + gap), height: panelH })),
      xAxis: kinds.map((_, i) => ({ type: 'value', gridIndex: i, name: i === kinds.length - 1 ? 't (s)' : '',
        nameLocation: 'middle', nameGap: 22, min: 'dataMin', max: 'dataMax' })),
      yAxis: kinds.map((k, i) => ({ type: 'value', gridIndex: i, scale: true, name: `${q(k).label} (${unitOf(k)})`,
        nameTextStyle: { align: 'left' } })),
      dataZoom: others.length ? zoomX(xIdx) : [],
      series: others.map((n) => ({ type: 'line', name: n, showSymbol: false, xAxisIndex: kinds.indexOf(kindOf[n] ?? 'other'),
        yAxisIndex: kinds.indexOf(kindOf[n] ?? 'other'), data: g.t.map((t, i) => [t, g.series[n][i]]) })),
      graphic: g.t.length ? [] : [{ type: 'text', left: 'center', top: 'middle',
        style: { text: active() ? 'waiting for the first gauge row' : 'no gauge rows', fill: '#999' } }],
    }, true);
    if (!g.t.length || !others.length) emptyChart(gauges.chart, !g.t.length ? (active() ? 'waiting for the first gauge row' : 'no gauge rows') : 'no gauges but the front');
    // The front against Martin & Moyce (1952), n² = 2, as /accuracy's "front" curve: the study's
    // scaling (tests/validation/metrics.py), computed by the service, the distance run from the
    // toe over the column height, d/H, against t √(g/H).
    const block = caseDoc?.fluid_blocks?.[0];
    const hasFront = g.names.includes('front');
    let acc = null, why = '';
    if (g.t.length) try { acc = await api(`/cases/${id}/accuracy?max_points=2000`); } catch (e) { why = e.message; }
    drawCurves((acc?.curves ?? []).filter((c) => c.name !== 'front'));
    if (!hasFront || !block) {
      frontNote.textContent = 'This case has no front gauge.';
      front.chart.setOption({ graphic: [{ type: 'text', left: 'center', top: 'middle', style: { text: 'no front gauge', fill: '#999' } }] }, true);
      return;
    }
    if (!g.t.length) { frontNote.textContent = ''; emptyChart(front.chart, active() ? 'waiting for the first gauge row' : 'no gauge rows'); return; }
    const curve = acc?.curves?.find((c) => c.name === 'front');
    if (!curve) { frontNote.textContent = `The front cannot be compared: ${why || 'no front curve from /accuracy'}.`; emptyChart(front.chart, 'no comparison'); return; }
    const H = curve.scale.H, a = block.max[0] - block.min[0];
    front.el.dataset.points = String(curve.run.length);
    front.el.dataset.referencePoints = String(curve.reference.points.length);
    frontNote.textContent = `d = x_front − x_toe, H the column height (${fmt(H)} m), g = ${fmt(curve.scale.g)} m/s². ` +
      `This column: height/width n² = ${fmt(H / a)}; the reference's n² = 2` +
      (Math.abs(H / a - 2) > 0.05 ? ', so part of any difference is the scene.' : '.') + ` Reference: ${curve.reference.label} (${curve.reference.file}).`;
    front.chart.setOption({
      animation: false,
      tooltip: { trigger: 'axis' },
      legend: { top: 0 },
      grid: { left: 55, right: 20, top: 48, bottom: 62 },
      xAxis: { type: 'value', name: curve.x, nameLocation: 'middle', nameGap: 26 },
      yAxis: { type: 'value', name: curve.y, min: 0 },
      dataZoom: zoomX(),
      series: [
        { type: 'line', name: 'this run', showSymbol: false, data: curve.run },
        { type: 'scatter', name: curve.reference.label, symbolSize: 7, data: curve.reference.points },
      ],
    }, true);
  }

  function drawCurves(curves) {
    curvesSection.hidden = curves.length === 0;
    curvesBox.dataset.curves = String(curves.length);
    for (const c of curves) {
      let k = curveCharts.get(c.name);
      if (!k) {
        k = mk({ 'data-testid': `curve-${c.name}`, 'aria-label': `${c.y} against ${c.reference.label}` });
        curveCharts.set(c.name, k);
        curvesBox.append(h('section', {}, h('h3', { text: `${c.name.replace(/_/g, ' ')}: ${c.y}` }), k.el,
          h('p', { class: 'muted', text: `Reference: ${c.reference.label} (${c.reference.file}).` })));
      }
      k.el.dataset.points = String(c.run.length);
      k.el.dataset.referencePoints = String(c.reference.points.length);
      k.chart.setOption({
        animation: false, tooltip: { trigger: 'axis' }, legend: { type: 'scroll', top: 0 },
        grid: { left: 64, right: 20, top: 36, bottom: 62 },
        xAxis: { type: 'value', name: c.x, nameLocation: 'middle', nameGap: 26 },
        yAxis: { type: 'value' },  // its quantity and unit are the panel's title
        dataZoom: zoomX(),
        series: [
          { type: 'line', name: 'this run', showSymbol: false, data: c.run },
          { type: 'scatter', name: c.reference.label, symbolSize: 7, data: c.reference.points },
        ],
      }, true);
    }
  }

  async function loadLayout() {
    const [t0, t1] = tRange;
    layoutSlider.min = String(t0);
    layoutSlider.max = String(Math.max(t1, t0));
    if (layoutFollowsEnd) layoutSlider.value = layoutSlider.max;
    const q = layoutFollowsEnd ? '' : `?t=${encodeURIComponent(layoutSlider.value)}`;
    const l = await api(`/cases/${id}/layout${q}`);
    layoutLabel.textContent = l.step === null ? 'no telemetry yet' : `step ${l.step}, t = ${fmt(l.t, 4)} s`;
    layout.el.dataset.ranks = String(l.ranks.length);
    const tank = caseDoc?.tank;
    const boxes = l.ranks.filter((r) => r.bounds);
    const palette = ['#0072b2', '#e69f00', '#009e73', '#cc79a7', '#56b4e9', '#d55e00', '#f0e442', '#999999'];
    const xs = boxes.flatMap((r) => [r.bounds.min[0], r.bounds.max[0]]);
    const ys = boxes.flatMap((r) => [r.bounds.min[1], r.bounds.max[1]]);
    const x0 = tank ? tank.min[0] : Math.min(...xs, 0), x1 = tank ? tank.max[0] : Math.max(...xs, 1);
    const y0 = tank ? tank.min[1] : Math.min(...ys, 0), y1 = tank ? tank.max[1] : Math.max(...ys, 1);
    // To scale: one metre is as long in x as in y; the plot is fitted into the panel and centred.
    const pad = { left: 50, right: 16, top: 40, bottom: 42 };
    const W = layout.el.clientWidth || 600;
    // The panel's height follows the tank's aspect (a long flume is not drawn in a tall box).
    const want = Math.round(pad.top + pad.bottom + (W - pad.left - pad.right) * (y1 - y0) / (x1 - x0));
    layout.el.style.height = `${Math.min(520, Math.max(220, want))}px`;
    const Hpx = layout.el.clientHeight || 400;
    layout.chart.resize();
    const scale = Math.min((W - pad.left - pad.right) / (x1 - x0), (Hpx - pad.top - pad.bottom) / (y1 - y0));
    const gw = (x1 - x0) * scale, gh = (y1 - y0) * scale;
    const left = pad.left + ((W - pad.left - pad.right) - gw) / 2;
    const top = pad.top + ((Hpx - pad.top - pad.bottom) - gh) / 2;
    layout.el.dataset.scale = String(scale);
    const solids = solidsOf(caseDoc);
    layout.el.dataset.solids = String(solids.length);
    if (!boxes.length && !tank) { emptyChart(layout.chart, 'no telemetry yet'); return; }
    layout.chart.setOption({
      animation: false,
      tooltip: {},
      legend: { type: 'scroll', top: 0 },
      grid: { left, top, width: gw, height: gh },
      // Zoom with the wheel, pan by dragging, on both axes together (the drawing stays to scale).
      dataZoom: [{ type: 'inside', xAxisIndex: 0, filterMode: 'none' }, { type: 'inside', yAxisIndex: 0, filterMode: 'none' }],
      xAxis: { type: 'value', name: 'x (m)', nameLocation: 'middle', nameGap: 24, min: x0, max: x1, splitLine: { show: false } },
      yAxis: { type: 'value', name: 'y (m)', nameLocation: 'middle', nameGap: 34, min: y0, max: y1, splitLine: { show: false } },
      series: [
        ...(tank ? [{ type: 'line', name: 'tank', silent: true, showSymbol: false, lineStyle: { color: '#1d2330', width: 2 },
          itemStyle: { color: '#1d2330' }, data: [[x0, y1], [x0, y0], [x1, y0], [x1, y1]] }] : []),
        // Solids (the resolved case's polygons and 3D box, x-y): outlined and hatched grey.
        ...solids.map((sd) => ({ type: 'line', name: sd.name, showSymbol: false, silent: false, z: 5,
          lineStyle: { color: '#333', width: 2 }, itemStyle: { color: '#555' },
          areaStyle: undefined, tooltip: { formatter: `solid ${sd.name}: ${sd.vertices.length} vertices` },
          data: [...sd.vertices, sd.vertices[0]],
          markArea: undefined })),
        ...boxes.map((r, i) => {
          const pxw = (r.bounds.max[0] - r.bounds.min[0]) * scale, pxh = (r.bounds.max[1] - r.bounds.min[1]) * scale;
          // A label only where it fits its box: the tooltip names every box.
          const text = pxw > 70 && pxh > 34 ? `rank ${r.rank}\n${r.n_fluid} fluid` : pxw > 18 && pxh > 14 ? String(r.rank) : '';
          return {
            type: 'scatter', name: `rank ${r.rank}`, symbolSize: 0, data: [],
            itemStyle: { color: palette[i % palette.length] },
            markArea: {
              itemStyle: { color: palette[i % palette.length], opacity: 0.3, borderColor: palette[i % palette.length], borderWidth: 1.5 },
              label: { show: text !== '', position: 'inside', color: '#1d2330', textBorderWidth: 0, formatter: text, lineHeight: 16 },
              tooltip: { formatter: `rank ${r.rank}: x ∈ [${fmt(r.bounds.min[0])}, ${fmt(r.bounds.max[0])}], y ∈ [${fmt(r.bounds.min[1])}, ${fmt(r.bounds.max[1])}]` +
                (l.dim === 3 ? ` (x–y projection)` : '') + `, ${r.n_fluid} fluid / ${r.n_total} total` },
              data: [[{ coord: [r.bounds.min[0], r.bounds.min[1]] }, { coord: [r.bounds.max[0], r.bounds.max[1]] }]],
            },
          };
        }),
      ],
    }, true);
  }

  // /summary: the engine's summary.json once the run has ended, the telemetry's totals before.
  async function loadSummary() {
    const [sm, queued] = await Promise.all([api(`/cases/${id}/summary`),
      record.state === 'queued' ? api('/cases?limit=500') : Promise.resolve(null)]);
    const eng = sm.engine && typeof sm.engine === 'object' ? sm.engine : null;
    const wall = wallTime(record);
    const perRank = Array.isArray(sm.per_rank) ? sm.per_rank : [];
    const sph = perRank.map((r) => r.sph_time).filter((x) => isFinite(x));
    const lbEff = sph.length > 1 && Math.max(...sph) > 0 ? sph.reduce((a, b) => a + b, 0) / sph.length / Math.max(...sph) : null;
    const stepsDone = record.last_step ?? sm.steps;
    const sps = wall > 0 && stepsDone ? stepsDone / wall : null;
    // The ETA from the freshest progress: /summary is read after the record, so its sim_time
    // can be past the record's (a record read before the first telemetry row says 0).
    const progress = Math.max(record.progress || 0,
      record.time_end > 0 && sm.sim_time > 0 ? Math.min(1, sm.sim_time / record.time_end) : 0);
    const eta = ACTIVE.has(record.state) && progress > 0 && wall > 0 ? wall * (1 - progress) / progress : null;
    const position = queued ? queued.items.filter((c) => c.state === 'queued' && c.id <= id).length : null;
    const time = (x) => (x ? new Date(x).toLocaleString() : '–');
    const rows = [
      ['E_max mean / max', (({ mean, max, from }) => `${fmt(mean)} / ${fmt(max)} (${from})`)(eMax(sm))],
      ['critical path', sm.critical_path_s === null || sm.critical_path_s === undefined ? '–' : `${fmt(sm.critical_path_s)} s`],
      ['load-balance efficiency', lbEff === null ? '– (one rank)' : `${fmt(lbEff * 100)} % (mean / max of the ranks' SPH time)`],
      ['parallel efficiency', 'needs a 1-rank run of the same case to compare with'],
      ['peak memory', eng?.peak_rss_mib !== undefined ? `${fmt(eng.peak_rss_mib)} MiB per rank (peak RSS)` : '– (when the run ends)'],
      ['core-µs per particle-step', eng ? fmt(eng.core_us_per_particle_step) : '– (when the run ends)'],
      ['wall reflections', eng ? String(eng.wall_reflections ?? '–') : '–'],
      ['lost particles', eng ? String(eng.lost_particles ?? '–') : '–'],
      ['submitted', time(record.submitted_at)],
      ['started', time(record.started_at)],
      ['ended', time(record.ended_at)],
      ...(position ? [['queue position', String(position)]] : []),
      ['ETA', eta === null ? '–' : duration(eta)],
      ['steps per second', sps === null ? '–' : fmt(sps)],
    ];
    const phases = [...new Set(perRank.flatMap((r) => Object.keys(r.comm_phases || {})))];
    const table = h('table', { class: 'per-rank', 'data-testid': 'summary-ranks' },
      h('thead', {}, h('tr', {}, ...['rank', 'SPH time (s)', 'comm time (s)', ...phases.map((p) => `${p} (s)`)].map((t) => h('th', { text: t })))),
      h('tbody', {}, ...perRank.map((r) => h('tr', {},
        h('td', { text: r.rank }), h('td', { text: fmt(r.sph_time) }), h('td', { text: fmt(r.comm_time) }),
        ...phases.map((p) => h('td', { text: fmt(r.comm_phases?.[p]) }))))));
    summaryBox.dataset.state = sm.state;
    summaryBox.dataset.ranks = String(perRank.length);
    summaryBox.replaceChildren(h('h2', { text: eng ? 'Summary' : 'Summary (so far, from the telemetry)' }),
      h('dl', { class: 'summary' }, ...rows.flatMap(([k, v]) => [h('dt', { text: k }), h('dd', { text: v })])),
      h('div', { class: 'scroll-x' }, table));
  }

  let lastArtifacts = [];
  async function loadArtifacts() {
    const a = await api(`/cases/${id}/artifacts`);
    lastArtifacts = a.items;
    // Real addresses (the API's), fetched with the token and handed over as a download: the
    // token never goes into a URL.
    artifacts.replaceChildren(...a.items.map((it) => h('li', {},
      apiLink(it.href, it.name, it.name, { 'data-href': it.href, 'data-kind': it.kind }),
      ` ${it.kind}, ${(it.size / 1024).toFixed(1)} KiB`)),
    h('li', {}, apiLink(`/api/v1/cases/${id}/archive`, `case-${id}.tar.gz`, `case-${id}.tar.gz`, { 'data-kind': 'archive' }),
      ' everything above and the checkpoints, as one archive'));
    if (!a.items.length) artifacts.append(h('li', { class: 'muted', text: 'none yet' }));
  }

  async function refresh() {
    record = await api(`/cases/${id}`).catch((e) => { e.final = true; throw e; });
    title.replaceChildren(`${record.name || 'case'} (case ${id}) `, stateBadge(record.state));
    info.textContent = `${record.ranks} ${record.ranks === 1 ? 'rank' : 'ranks'} · progress ${Math.round(record.progress * 100)} % · ` +
      `t = ${fmt(record.sim_time)} of ${fmt(record.time_end)} s · ${record.steps} telemetry steps · wall ${duration(wallTime(record))}` +
      (record.reason && !FAILED.has(record.state) ? ` · ${record.reason}` : '');
    errorSlot.replaceChildren(...(FAILED.has(record.state) ? [caseError(record)] : []));
    // A case that ended without telemetry has nothing to chart: no empty axes with a 0-1 scale.
    // Decided with the error box, before any await (ui.failed-case once saw the reason shown
    // beside a still-visible empty heat map while /artifacts was in flight).
    const nothing = !ACTIVE.has(record.state) && record.steps === 0;
    charted.querySelectorAll(':scope > section, :scope > .grid').forEach((el) => { el.hidden = nothing && !el.contains(artifacts); });
    if (nothing) summaryBox.hidden = true;
    cancelButton.hidden = !ACTIVE.has(record.state);
    // Hidden with the state it belongs to, not after the artifact requests below (ui.resume once
    // saw "running" beside a still-visible Resume button).
    if (!RESUMABLE.has(record.state)) resumeButton.hidden = true;
    if (record.cancel_requested) { cancelButton.disabled = true; cancelButton.textContent = 'Cancelling…'; }
    // The case files, asked for only once /artifacts lists them (no 404 while a run starts):
    // case.json as stored, and the engine's case.resolved.json (solids, defaults) once written.
    await loadArtifacts();
    const listed = (n) => lastArtifacts.some((it) => it.name === n);
    if (!submittedDoc && listed('case.json')) submittedDoc = await api(`/cases/${id}/artifacts/case.json`).catch(() => null);
    if (!resolvedDoc && listed('case.resolved.json')) resolvedDoc = await api(`/cases/${id}/artifacts/case.resolved.json`).catch(() => null);
    caseDoc = resolvedDoc ?? submittedDoc;
    cloneButton.disabled = caseJsonButton.disabled = !submittedDoc;
    resolvedButton.disabled = !resolvedDoc;
    // Resume: a failed, cancelled or interrupted run whose case writes checkpoints.
    resumeButton.hidden = !(RESUMABLE.has(record.state) && Number(caseDoc?.output?.checkpoint_interval) > 0);
    if (nothing) return;
    summaryBox.hidden = false;
    await loadHeatmap();
    await Promise.all([loadSummary(), loadParticles(), loadSteps(), loadGauges(), loadLayout()]);
    await viewer.update(lastArtifacts);
  }

  const poll = poller(refresh, 2000, active, (e) => (e.status === 404
    ? `There is no case ${id} on this service (it may have been deleted, or the address is wrong). The page stopped refreshing.`
    : `${e.message}. The page stopped refreshing.`));
  metricSelect.addEventListener('change', () => loadHeatmap().catch((e) => say(e.message)));
  aggSelect.addEventListener('change', () => loadHeatmap().catch((e) => say(e.message)));
  for (const input of [heatFrom, heatTo]) input.addEventListener('change', () => loadHeatmap().catch((e) => say(e.message)));
  layoutSlider.addEventListener('input', () => {
    layoutFollowsEnd = Number(layoutSlider.value) >= Number(layoutSlider.max);
    loadLayout().catch((e) => say(e.message));
  });
  return () => { poll.stop(); charts.forEach((c) => c.dispose()); };
}

// ------------------------------------------------------------------ snapshot viewer

// The particles of one snapshot from /snapshots/{name} (a downsampled view, at most
// VIEW_POINTS; the page never loads a whole HDF5 file), drawn on a canvas to scale, coloured
// by pressure, speed or owning rank (the subdomain boxes of /layout at the snapshot's step),
// with those boxes and the tank drawn over them; previous / next step through the snapshots.
const VIEW_POINTS = 100000;
function viridisAt(u) {
  const x = Math.min(1, Math.max(0, u)) * (VIRIDIS.length - 1), i = Math.min(VIRIDIS.length - 2, Math.floor(x)), f = x - i;
  const c = (hex) => [1, 3, 5].map((k) => parseInt(hex.slice(k, k + 2), 16));
  const [a, b] = [c(VIRIDIS[i]), c(VIRIDIS[i + 1])];
  return a.map((v, k) => Math.round(v + (b[k] - v) * f));
}
const RANK_COLOURS = ['#0072b2', '#e69f00', '#009e73', '#cc79a7', '#56b4e9', '#d55e00', '#f0e442', '#999999'];

function snapshotViewer(id, doc) {
  const canvas = h('canvas', { width: 800, height: 400, tabindex: 0,
    'aria-label': 'particles of the chosen snapshot: the wheel or + and − zoom, a drag or the arrow keys pan, 0 or a double click resets' });
  const pick = h('select', { 'data-testid': 'snapshot-select', 'aria-label': 'snapshot' });
  const colour = h('select', { 'data-testid': 'snapshot-colour', 'aria-label': 'colour by' },
    h('option', { value: 'pressure', text: 'pressure (Pa)' }), h('option', { value: 'speed', text: 'speed (m/s)' }),
    h('option', { value: 'rank', text: 'owning rank' }));
  const prev = h('button', { type: 'button', text: '◀ previous', 'aria-label': 'previous snapshot' });
  const next = h('button', { type: 'button', text: 'next ▶', 'aria-label': 'next snapshot' });
  const resetView = h('button', { type: 'button', text: 'reset view', 'data-testid': 'snapshot-reset', 'aria-label': 'reset the zoom and pan' });
  const note = h('p', { class: 'muted' });
  const box = h('div', { 'data-testid': 'snapshot-viewer', 'data-points': 0, 'data-zoom': 1, class: 'viewer' }, canvas);
  const section = h('section', { hidden: true }, h('div', { class: 'toolbar' }, h('h2', { text: 'Particles' }),
    prev, pick, next, h('label', {}, 'colour ', colour), resetView), box, note);
  let names = [], view = null, layout = null, loading = null;
  // Zoom and pan: `zoom` (1 = the whole tank) times the fitted scale, and the world point at the
  // drawing's lower-left corner (null = the fitted one). Kept across snapshots, so stepping
  // through them stays on the same region.
  let zoom = 1, origin = null, fit = null;
  const load = async () => {
    const name = pick.value;
    if (!name) return;
    const mine = (loading = name);
    const v = await api(`/cases/${id}/snapshots/${encodeURIComponent(name)}?max_points=${VIEW_POINTS}`);
    const l = await api(`/cases/${id}/layout?step=${v.step}`).catch(() => null);
    if (mine !== loading) return;
    view = v; layout = l;
    draw();
  };
  function draw() {
    if (!view) return;
    const t0 = performance.now();
    const d = doc(), D = view.dimension, n = view.n;
    const tank = d?.tank;
    let x0 = Infinity, x1 = -Infinity, y0 = Infinity, y1 = -Infinity;
    for (let i = 0; i < n; ++i) {
      const x = view.position[i * D], y = view.position[i * D + 1];
      if (x < x0) x0 = x; if (x > x1) x1 = x; if (y < y0) y0 = y; if (y > y1) y1 = y;
    }
    if (tank) { x0 = Math.min(x0, tank.min[0]); x1 = Math.max(x1, tank.max[0]); y0 = Math.min(y0, tank.min[1]); y1 = Math.max(y1, tank.max[1]); }
    if (!(x1 > x0)) { x0 = 0; x1 = 1; } if (!(y1 > y0)) { y0 = 0; y1 = 1; }
    const W = Math.max(200, box.clientWidth || 800);
    const fitted = Math.min((W - 20) / (x1 - x0), 560 / (y1 - y0));
    const Hc = Math.ceil((y1 - y0) * fitted) + 20;
    fit = { x0, y0, scale: fitted, height: Hc };
    const scale = fitted * zoom;
    if (!origin || zoom === 1) origin = [x0, y0];
    [x0, y0] = origin;
    const dpr = window.devicePixelRatio || 1;
    canvas.width = Math.round(W * dpr); canvas.height = Math.round(Hc * dpr);
    canvas.style.width = `${W}px`; canvas.style.height = `${Hc}px`;
    const ctx = canvas.getContext('2d');
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    ctx.clearRect(0, 0, W, Hc);
    const px = (x) => 10 + (x - x0) * scale, py = (y) => Hc - 10 - (y - y0) * scale;
    const boxes = (layout?.ranks ?? []).filter((r) => r.bounds);
    const by = colour.value;
    const values = by === 'pressure' ? view.pressure : view.speed;
    let lo = Infinity, hi = -Infinity;
    if (by !== 'rank') for (let i = 0; i < n; ++i) { const v = values[i]; if (v !== null) { if (v < lo) lo = v; if (v > hi) hi = v; } }
    const r = Math.max(1, Math.min(4 * Math.sqrt(zoom), 0.45 * (d?.particle_spacing ?? 0.01) * Math.sqrt(view.stride) * scale));
    // Points off the drawing are skipped (zoomed in, most are).
    const vx1 = x0 + (W - 10) / scale + r / scale, vy1 = y0 + (Hc - 10) / scale + r / scale;
    const vx0 = x0 - 10 / scale - r / scale, vy0 = y0 - 10 / scale - r / scale;
    // Points by colour bucket: 64 fill styles, one path each, so 100,000 points are 64 fills.
    const buckets = new Map();
    let drawn = 0;
    for (let i = 0; i < n; ++i) {
      const x = view.position[i * D], y = view.position[i * D + 1];
      if (x < vx0 || x > vx1 || y < vy0 || y > vy1) continue;
      ++drawn;
      let key;
      if (by === 'rank') {
        const k = boxes.findIndex((b) => x >= b.bounds.min[0] && x <= b.bounds.max[0] && y >= b.bounds.min[1] && y <= b.bounds.max[1]);
        key = k < 0 ? '#000000' : RANK_COLOURS[boxes[k].rank % RANK_COLOURS.length];
      } else {
        const v = values[i];
        const u = v === null ? 0 : hi > lo ? (v - lo) / (hi - lo) : 0.5;
        key = Math.round(u * 63);
      }
      let path = buckets.get(key);
      if (!path) { path = new Path2D(); buckets.set(key, path); }
      path.rect(px(x) - r, py(y) - r, 2 * r, 2 * r);
    }
    for (const [key, path] of buckets) {
      ctx.fillStyle = typeof key === 'string' ? key : `rgb(${viridisAt(key / 63).join(',')})`;
      ctx.fill(path);
    }
    ctx.lineWidth = 1.5;
    // A subdomain's bounds may reach past the tank (its outer halo): drawn inside the tank only.
    ctx.save();
    if (tank) { ctx.beginPath(); ctx.rect(px(tank.min[0]), py(tank.max[1]), (tank.max[0] - tank.min[0]) * scale, (tank.max[1] - tank.min[1]) * scale); ctx.clip(); }
    for (const b of boxes) {
      ctx.strokeStyle = RANK_COLOURS[b.rank % RANK_COLOURS.length];
      ctx.strokeRect(px(b.bounds.min[0]), py(b.bounds.max[1]), (b.bounds.max[0] - b.bounds.min[0]) * scale, (b.bounds.max[1] - b.bounds.min[1]) * scale);
    }
    ctx.restore();
    ctx.strokeStyle = '#1d2330'; ctx.lineWidth = 2;
    if (tank) { ctx.beginPath(); ctx.moveTo(px(tank.min[0]), py(tank.max[1])); ctx.lineTo(px(tank.min[0]), py(tank.min[1]));
      ctx.lineTo(px(tank.max[0]), py(tank.min[1])); ctx.lineTo(px(tank.max[0]), py(tank.max[1])); ctx.stroke(); }
    // Solids over the particles: translucent grey polygons with a dark outline.
    const solids = solidsOf(d);
    for (const sd of solids) {
      ctx.beginPath();
      sd.vertices.forEach(([x, y], k) => (k ? ctx.lineTo(px(x), py(y)) : ctx.moveTo(px(x), py(y))));
      ctx.closePath();
      ctx.fillStyle = 'rgba(90, 90, 90, 0.45)'; ctx.fill();
      ctx.strokeStyle = '#1d2330'; ctx.lineWidth = 2; ctx.stroke();
    }
    box.dataset.solids = String(solids.length);
    // The drawing's mapping (CSS pixels), for tests: x_px = 10 + (x - x0) scale, y_px = height - 10 - (y - y0) scale.
    box.dataset.map = JSON.stringify({ x0, y0, scale, height: Hc });
    box.dataset.zoom = String(zoom);
    canvas.style.touchAction = zoom > 1 ? 'none' : 'auto';  // a drag pans once zoomed, else scrolls the page
    const ms = performance.now() - t0;
    // data-points: the points drawn (the contract), all of the view's unless zoomed in.
    box.dataset.points = String(drawn);
    box.dataset.loaded = String(n);
    box.dataset.snapshot = view.name;
    box.dataset.colour = by;
    box.dataset.drawMs = ms.toFixed(1);
    note.textContent = `${view.name}: t = ${fmt(view.time, 4)} s, step ${view.step}; ${drawn} of ${view.n_total} particles drawn` +
      (view.stride > 1 ? ` (every ${view.stride}th by id)` : '') +
      (by === 'rank' ? '; colour: the subdomain holding the particle at that step' : `; viridis from ${fmt(lo)} to ${fmt(hi)} ${by === 'pressure' ? 'Pa' : 'm/s'}`) +
      (D === 3 ? '; x–y projection' : '') + (zoom > 1 ? `; zoom ×${fmt(zoom, 3)}` : '') + `; drawn in ${ms.toFixed(0)} ms.`;
  }
  // Zoom by `k` about the canvas point (mx, my) in CSS pixels, which stays where it is.
  function zoomAt(k, mx, my) {
    if (!view || !fit) return;
    const s = fit.scale * zoom, wx = origin[0] + (mx - 10) / s, wy = origin[1] + (fit.height - 10 - my) / s;
    zoom = Math.min(500, Math.max(1, zoom * k));
    const s2 = fit.scale * zoom;
    origin = zoom === 1 ? null : [wx - (mx - 10) / s2, wy - (fit.height - 10 - my) / s2];
    draw();
  }
  function panBy(dx, dy) {
    if (!view || !fit || zoom === 1) return;
    const s = fit.scale * zoom;
    origin = [origin[0] - dx / s, origin[1] + dy / s];
    draw();
  }
  const at = (e) => { const b = canvas.getBoundingClientRect(); return [e.clientX - b.left, e.clientY - b.top]; };
  canvas.addEventListener('wheel', (e) => { e.preventDefault(); zoomAt(Math.exp(-e.deltaY * 0.002), ...at(e)); }, { passive: false });
  let drag = null;
  canvas.addEventListener('pointerdown', (e) => { drag = at(e); canvas.setPointerCapture(e.pointerId); });
  canvas.addEventListener('pointermove', (e) => {
    if (!drag) return;
    const p = at(e);
    panBy(p[0] - drag[0], p[1] - drag[1]);
    drag = p;
  });
  const endDrag = () => { drag = null; };
  canvas.addEventListener('pointerup', endDrag);
  canvas.addEventListener('pointercancel', endDrag);
  const reset = () => { zoom = 1; origin = null; draw(); };
  canvas.addEventListener('dblclick', reset);
  resetView.addEventListener('click', reset);
  canvas.addEventListener('keydown', (e) => {
    const W = canvas.clientWidth, Hc = canvas.clientHeight, keys = {
      '+': () => zoomAt(1.5, W / 2, Hc / 2), '=': () => zoomAt(1.5, W / 2, Hc / 2),
      '-': () => zoomAt(1 / 1.5, W / 2, Hc / 2), '0': reset,
      ArrowLeft: () => panBy(W / 8, 0), ArrowRight: () => panBy(-W / 8, 0),
      ArrowUp: () => panBy(0, Hc / 8), ArrowDown: () => panBy(0, -Hc / 8),
    };
    if (keys[e.key]) { e.preventDefault(); keys[e.key](); }
  });
  const step = (k) => {
    const i = names.indexOf(pick.value) + k;
    if (i >= 0 && i < names.length) { pick.value = names[i]; load().catch((e) => say(e.message)); }
  };
  prev.addEventListener('click', () => step(-1));
  next.addEventListener('click', () => step(1));
  pick.addEventListener('change', () => load().catch((e) => say(e.message)));
  colour.addEventListener('change', draw);
  return {
    section,
    // Called with /artifacts' items on each refresh: new snapshots join the list.
    async update(items) {
      const now = items.filter((it) => it.kind === 'snapshot').map((it) => it.name).sort();
      section.hidden = now.length === 0;
      if (now.join() === names.join()) return;
      const keep = pick.value, follow = !keep || keep === names.at(-1);
      names = now;
      pick.replaceChildren(...names.map((n) => h('option', { value: n, text: n })));
      pick.value = follow || !names.includes(keep) ? names.at(-1) ?? '' : keep;
      await load();
    },
  };
}

// ------------------------------------------------------------------ compare

// E_max mean and max: the engine's load-balancing checks when it made any, else the
// telemetry's per-step E_max (a run without balancing reports 0 checks and E_max 0).
function eMax(sm) {
  const lb = sm.load_balance || {}, tl = sm.telemetry?.load_balance;
  if (lb.checks === 0 && tl) return { mean: tl.e_max_mean, max: tl.e_max_max, from: 'per step, telemetry' };
  return { mean: lb.e_max_mean, max: lb.e_max_max, from: lb.checks ? `${lb.checks} balancing checks` : 'per step' };
}

function compareView(ids) {
  const charts = [];
  const chart = (attrs) => {
    const el = h('div', { class: 'chart', role: 'img', ...attrs });
    let c = null;
    return { el, get chart() { if (!c) { c = chartIn(el); charts.push(c); } return c.chart; } };
  };
  const root = h('div', { 'data-testid': 'compare', 'data-cases': ids.join(',') });
  app.append(h('p', {}, link('/', '← all cases')), root);
  if (ids.length < 2) {
    root.append(h('section', {}, h('h2', { text: 'Compare' }), h('p', { text: 'Pick two or more cases in the list to compare them.' })));
    return () => {};
  }
  const columns = h('div', { class: 'compare-columns', style: `--n: ${ids.length}` });
  const cards = ids.map((cid) => {
    const heat = chart({ 'data-testid': 'compare-heatmap', 'data-case-id': cid, 'aria-label': `per-rank SPH time heat map of case ${cid}` });
    const head = h('h2', { text: `case ${cid}` });
    const facts = h('dl', { class: 'summary', 'data-testid': 'compare-summary', 'data-case-id': cid });
    const card = h('section', { 'data-case-id': cid }, head, facts, heat.el);
    columns.append(card);
    return { cid, heat, head, facts, doc: null, record: null };
  });
  const front = chart({ 'data-testid': 'compare-front', 'aria-label': 'the fronts of the compared cases against Martin and Moyce' });
  const cost = chart({ 'data-testid': 'compare-cost', 'data-points': 0, 'aria-label': 'accuracy against cost, one point per case' });
  const costNote = h('p', { class: 'muted' });
  // Accuracy (a metric of /accuracy, computed by the service as tests/validation/metrics.py
  // does) against cost (wall time or core-seconds), one point per case.
  const accSelect = h('select', { 'data-testid': 'accuracy-metric', 'aria-label': 'accuracy metric' });
  const costSelect = h('select', { 'data-testid': 'cost-metric', 'aria-label': 'cost' },
    h('option', { value: 'wall', text: 'wall time (s)' }), h('option', { value: 'core', text: 'core-seconds (wall × ranks)' }));
  let lastRows = null, userPicked = false;
  // The study's error metrics (tests/validation/metrics.py), in this order of preference.
  const ERRORS = ['front_rms_H', 'front_lead_H', 'plateau_err', 'noise', 'hf_energy', 'impact_time_err', 'impact_peak_err',
    'p_rms_marrone', 'p_rms_marrone_low', 'plateau_0267H_err_marrone', 'hydrostatic_err', 'surface_drift_dx'];
  root.append(h('section', {}, h('h2', { text: `Comparing cases ${ids.join(', ')}` }),
    h('p', { class: 'muted', text: 'Per-rank SPH time heat maps, summaries and the front of each case, refreshed while any of them runs.' })),
  columns,
  h('div', { class: 'grid' },
    h('section', {}, h('h2', { text: 'Front, d/H against t √(g/H)' }), front.el),
    h('section', {}, h('div', { class: 'toolbar' }, h('h2', { text: 'Accuracy against cost' }),
      h('label', {}, 'error ', accSelect), h('label', {}, 'cost ', costSelect)), cost.el, costNote)));
  accSelect.addEventListener('change', () => { userPicked = true; if (lastRows) drawCost(lastRows); });
  costSelect.addEventListener('change', () => lastRows && drawCost(lastRows));

  let anyActive = true;
  async function refresh() {
    const rows = await Promise.all(cards.map(async (k) => {
      k.record = await api(`/cases/${k.cid}`).catch((e) => { e.final = true; throw e; });
      if (!k.doc) k.doc = await api(`/cases/${k.cid}/artifacts/case.json`).catch(() => null);
      const [sm, hm, acc] = await Promise.all([api(`/cases/${k.cid}/summary`),
        api(`/cases/${k.cid}/heatmap?metric=sph_time&bins=100`), api(`/cases/${k.cid}/accuracy?max_points=2000`)]);
      return { k, sm, hm, acc };
    }));
    anyActive = rows.some(({ k }) => ACTIVE.has(k.record.state));
    let hi = 0;
    for (const { hm } of rows) for (const row of hm.values) for (const v of row) if (v !== null) hi = Math.max(hi, v);
    const frontSeries = [];
    let refDrawn = false;
    for (const { k, sm, hm, acc } of rows) {
      const r = k.record, eng = sm.engine && typeof sm.engine === 'object' ? sm.engine : null;
      k.head.replaceChildren(`${r.name || 'case'} (case ${k.cid}) `, stateBadge(r.state));
      // The front in the study's scaling, as the service computes it (/accuracy's "front" curve).
      const fm = (acc.curves ?? []).find((c) => c.name === 'front');
      const wall = eng?.wall_time_s ?? sm.wall_time_s;
      const facts = [
        ['ranks', String(r.ranks)], ['spacing', k.doc ? `${fmt(k.doc.particle_spacing)} m` : '–'],
        ['progress', `${Math.round(r.progress * 100)} %`], ['steps', String(r.last_step ?? sm.steps ?? '–')],
        ['wall time', duration(wall ?? null)], ['E_max mean / max', `${fmt(eMax(sm).mean)} / ${fmt(eMax(sm).max)}`],
        ['critical path', sm.critical_path_s == null ? '–' : `${fmt(sm.critical_path_s)} s`],
        ['core-µs per particle-step', eng ? fmt(eng.core_us_per_particle_step) : '–'],
        ['front RMS d/H vs M&M', acc.metrics.front_rms_H == null ? '–' : `${fmt(acc.metrics.front_rms_H)} (${acc.metrics.front_points} points)`],
      ];
      k.facts.replaceChildren(...facts.flatMap(([a, b]) => [h('dt', { text: a }), h('dd', { text: b })]));
      k.facts.dataset.state = r.state;
      k.wall = wall;
      k.heat.el.dataset.ranks = String(hm.ranks);
      const data = [];
      hm.values.forEach((row, b) => row.forEach((v, rk) => { if (v !== null) data.push([b, rk, v]); }));
      if (!data.length) emptyChart(k.heat.chart, ACTIVE.has(r.state) ? 'no telemetry yet' : 'no telemetry');
      else k.heat.chart.setOption({
        animation: false,
        tooltip: { formatter: (p) => `rank ${p.value[1]}, t = ${fmt(hm.t[p.value[0]])} s<br>mean SPH time per step: ${fmt(p.value[2], 4)} s` },
        grid: { left: 36, right: 12, top: 10, bottom: 120 },
        dataZoom: [{ type: 'inside', xAxisIndex: 0, filterMode: 'none' },
          { type: 'slider', xAxisIndex: 0, filterMode: 'none', height: 14, bottom: 70, showDetail: false }],
        xAxis: { type: 'category', name: 'simulated time (s)', nameLocation: 'middle', nameGap: 22, data: hm.t.map((t) => fmt(t, 3)) },
        yAxis: { type: 'category', data: Array.from({ length: hm.ranks }, (_, i) => String(i)) },
        // One colour scale for all the compared maps, so that colours compare across cases.
        visualMap: { min: 0, max: hi > 0 ? hi : 1, orient: 'horizontal', left: 'center', bottom: 0, itemHeight: 120, calculable: true,
          text: ['SPH time per step (s)', ''], formatter: (v) => fmt(v, 2), inRange: { color: VIRIDIS } },
        series: [{ type: 'heatmap', data, progressive: 0 }],
      }, true);
      if (fm) {
        frontSeries.push({ type: 'line', name: `case ${k.cid}`, showSymbol: false, data: fm.run });
        if (!refDrawn) { frontSeries.push({ type: 'scatter', name: fm.reference.label, symbolSize: 7, data: fm.reference.points }); refDrawn = true; }
      }
    }
    front.chart.setOption({
      animation: false, tooltip: { trigger: 'axis' }, legend: { type: 'scroll', top: 0 },
      grid: { left: 55, right: 20, top: 48, bottom: 62 },
      xAxis: { type: 'value', name: 't √(g/H)', nameLocation: 'middle', nameGap: 24 },
      yAxis: { type: 'value', name: 'd/H', min: 0 }, dataZoom: zoomX(), series: frontSeries,
    }, true);
    lastRows = rows;
    drawCost(rows);
  }

  // The error metrics that every compared case has, for the error select (front_rms_H first).
  function drawCost(rows) {
    const names = ERRORS.filter((n) => rows.every(({ acc }) => typeof acc.metrics[n] === 'number'));
    // The user's choice stays; else the first error metric the cases share (the front's RMS).
    const keep = userPicked ? accSelect.value : names[0];
    if (names.join() !== [...accSelect.options].map((o) => o.value).join())
      accSelect.replaceChildren(...names.map((n) => h('option', { value: n, text: n })));
    accSelect.value = names.includes(keep) ? keep : names[0] ?? '';
    const metric = accSelect.value, byCore = costSelect.value === 'core';
    const points = [];
    for (const { k, acc } of rows) {
      const v = acc.metrics[metric], c = byCore ? k.wall * k.record.ranks : k.wall;
      // Errors that can be negative (plateau_err, leads) are compared by their size.
      if (typeof v === 'number' && c > 0) points.push({ name: `case ${k.cid}`, value: [c, Math.abs(v)], cid: k.cid, partial: !acc.complete });
    }
    const scenes = new Set(cards.map((k) => JSON.stringify([k.doc?.tank, k.doc?.fluid_blocks])));
    costNote.textContent = `Error: |${metric || '–'}| from /accuracy (the study's metric, computed by the service from the gauges and the references; lower is better); ` +
      `cost: ${byCore ? 'wall time × ranks' : "the run's wall time"}. Hollow points: runs still going (their metric so far). ` +
      `${scenes.size > 1 ? 'The cases are not all of one scene, so their errors do not compare.' : 'One scene: the points compare.'}`;
    cost.el.dataset.points = String(points.length);
    cost.el.dataset.metric = metric;
    if (!points.length) { emptyChart(cost.chart, metric ? 'no case with this metric yet' : 'no metric common to these cases yet'); return; }
    cost.chart.setOption({
      animation: false, tooltip: { formatter: (p) => `${p.name}: ${byCore ? 'core-seconds' : 'wall'} ${fmt(p.value[0])} s, |${metric}| ${fmt(p.value[1])}` },
      grid: { left: 60, right: 40, top: 40, bottom: 70 },
      xAxis: { type: 'log', name: byCore ? 'core-seconds' : 'wall time (s)', nameLocation: 'middle', nameGap: 28 },
      yAxis: { type: 'value', name: `|${metric}|`, min: 0 },
      dataZoom: [...zoomX(), { type: 'inside', yAxisIndex: 0, filterMode: 'none' }],
      series: [{ type: 'scatter', symbolSize: 12, data: points.map((p) => ({ ...p, itemStyle: p.partial ? { color: '#fff', borderColor: '#21918c', borderWidth: 2 } : { color: '#21918c' } })),
        label: { show: true, position: 'right', formatter: (p) => p.name } }],
    }, true);
  }
  const poll = poller(refresh, 3000, () => anyActive, (e) => `${e.status === 404 ? 'One of the compared cases does not exist' : e.message}. The page stopped refreshing.`);
  return () => { poll.stop(); charts.forEach((c) => c.dispose()); };
}

route();
