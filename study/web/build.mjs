// Bundles the study front end (jsPsych and its plugins from npm) into dist/ so a study
// runs with no CDN: dist/index.html, dist/study.js, dist/study.css. Run: node build.mjs
import { build } from "esbuild";
import { copyFileSync, mkdirSync, rmSync } from "node:fs";

const out = new URL("./dist/", import.meta.url).pathname;
rmSync(out, { recursive: true, force: true });
mkdirSync(out, { recursive: true });
await build({
  entryPoints: { study: "src/main.js" },
  bundle: true,
  minify: true,
  sourcemap: false,
  format: "iife",
  target: ["es2020"],
  outdir: out,
  legalComments: "eof",
  logLevel: "warning",
});
copyFileSync(new URL("./src/index.html", import.meta.url), out + "index.html");
console.log(`built ${out}study.js, study.css, index.html`);
