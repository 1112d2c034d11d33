// Builds the page into dist/ (safe to re-run): index.html, and under dist/assets/ the page's
// modules, its style sheet, the Martin & Moyce reference and ECharts' prebuilt ES module.
import { cpSync, mkdirSync, readdirSync, rmSync, existsSync } from 'node:fs';
import { dirname, join } from 'node:path';
import { fileURLToPath } from 'node:url';

const here = dirname(fileURLToPath(import.meta.url));
const src = join(here, 'src');
const dist = join(here, 'dist');
const echarts = join(here, 'node_modules', 'echarts', 'dist', 'echarts.esm.min.mjs');
if (!existsSync(echarts)) {
  console.error(`missing ${echarts}: run \`npm ci\` in ${here} first`);
  process.exit(1);
}
rmSync(dist, { recursive: true, force: true });
mkdirSync(join(dist, 'assets'), { recursive: true });
cpSync(join(src, 'index.html'), join(dist, 'index.html'));
for (const name of readdirSync(src))
  if (name !== 'index.html') cpSync(join(src, name), join(dist, 'assets', name));
cpSync(echarts, join(dist, 'assets', 'echarts.esm.min.mjs'));
console.log(`built ${dist}`);
