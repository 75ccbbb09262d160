// Injected first into a copy of a report page by tests/report_browser.rs: records every error the
// page logs or raises, and once the page has loaded, what the test asserts on, printed into the
// page so that `chromium --dump-dom` carries it out.
(() => {
  const errors = [];
  const logged = console.error.bind(console);
  console.error = (...args) => { errors.push("console.error: " + args.join(" ")); logged(...args); };
  window.addEventListener("error", (e) => {
    const what = e.message || (e.target && (e.target.src || e.target.href)) || "unknown";
    errors.push("error: " + String(what).slice(0, 200));
  }, true);
  window.addEventListener("unhandledrejection", (e) => errors.push("unhandled rejection: " + e.reason));
  window.addEventListener("load", () => setTimeout(() => {
    const images = [...document.images].map((img) => ({
      src: img.getAttribute("src").slice(0, 60),
      natural_width: img.naturalWidth,
      right: Math.ceil(img.getBoundingClientRect().right),
    }));
    const hrefs = [...document.querySelectorAll("[href]")].map((a) => a.getAttribute("href"));
    const dead_anchors = hrefs.filter((h) => h.startsWith("#") && h.length > 1
      && !document.getElementById(decodeURIComponent(h.slice(1))));
    const check = {
      viewport_width: document.documentElement.clientWidth,
      page_width: document.documentElement.scrollWidth,
      images, hrefs, dead_anchors, errors,
    };
    // The marker is spelled in two parts so that this script's own text never matches it.
    const text = "ROPELINE-" + "CHECK " + JSON.stringify(check) + " ROPELINE-" + "END";
    if (window.parent !== window) {
      window.parent.postMessage(text, "*");
    } else {
      const out = document.createElement("pre");
      out.textContent = text;
      document.body.appendChild(out);
    }
  }, 0));
})();
