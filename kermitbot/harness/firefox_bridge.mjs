// Debian's Firefox driven by puppeteer-core over WebDriver BiDi, for kermitbot/harness/engines.py:
// one JSON request a line on stdin, one JSON answer a line on stdout ({ok, value} or {ok:false,
// error}). Started with a JSON launch spec as its only argument: {executable, headless, width,
// height}. puppeteer-core downloads no browser.
import { createInterface } from "node:readline";
import puppeteer from "puppeteer-core";

const spec = JSON.parse(process.argv[2]);
const browser = await puppeteer.launch({
  browser: "firefox",
  protocol: "webDriverBiDi",
  executablePath: spec.executable,
  headless: spec.headless,
  defaultViewport: spec.headless ? { width: spec.width, height: spec.height } : null,
  args: spec.headless ? [] : [`--width=${spec.width}`, `--height=${spec.height}`],
  // a fresh profile that never asks anything of the participant
  extraPrefsFirefox: { "browser.shell.checkDefaultBrowser": false, "datareporting.policy.dataSubmissionEnabled": false },
});
const page = (await browser.pages())[0] || await browser.newPage();
const errors = [];
page.on("pageerror", (error) => errors.push(String(error && error.message ? error.message : error)));

const ops = {
  goto: ({ url }) => page.goto(url).then(() => null),
  url: () => page.url(),
  // a locator waits until the element is there, visible and still, as a participant would
  click: ({ selector }) => page.locator(selector).click().then(() => null),
  press: ({ key }) => page.keyboard.press(key).then(() => null),
  evaluate: ({ source, arg }) => page.evaluate(`(${source})(${JSON.stringify(arg ?? null)})`),
  errors: () => errors.splice(0),
  close: async () => { await browser.close(); return null; },
};

const answer = (message) => process.stdout.write(`${JSON.stringify(message)}\n`);
answer({ ok: true, value: await browser.version() });
const lines = createInterface({ input: process.stdin });
for await (const line of lines) {
  const request = JSON.parse(line);
  try {
    answer({ ok: true, value: (await ops[request.op](request)) ?? null });
  } catch (error) {
    answer({ ok: false, error: String(error && error.stack ? error.stack : error) });
  }
  if (request.op === "close") break;
}
process.exit(0);
