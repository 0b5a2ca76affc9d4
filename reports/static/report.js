/* shadowproof report: the metric switch and error bound of the overview, and the
   comparison viewer of a case page. Plain JavaScript, no network, no libraries. */
(function () {
  "use strict";

  /* The slack of harness/compare/pareto.py BOUND_SLACK: 1 - value rounds. */
  var BOUND_SLACK = 1e-9;

  function fmt(x) {
    return Number(x).toPrecision(4).replace(/\.?0+(e|$)/, "$1");
  }

  /* --- animated case: frame slider and play --- */
  function setupFrames() {
    document.querySelectorAll("[data-frames]").forEach(function (viewer) {
      var root = viewer.dataset.root || "";
      var layers = {errors: JSON.parse(viewer.dataset.frames || "[]"),
                    cascades: JSON.parse(viewer.dataset.cascades || "[]")};
      var slider = viewer.querySelector("[data-frame-slider]");
      var play = viewer.querySelector("[data-frame-play]");
      var label = viewer.querySelector("[data-frame-label]");
      var timer = null;
      function show(k) {
        slider.value = String(k);
        viewer.querySelectorAll("img[data-frame]").forEach(function (img) {
          var list = layers[img.dataset.frame] || [];
          if (list[k]) img.src = root + list[k];
        });
        label.textContent = "frame " + k + " of " + layers.errors.length;
      }
      slider.addEventListener("input", function () { show(Number(slider.value)); });
      play.addEventListener("click", function () {
        if (timer !== null) {
          clearInterval(timer);
          timer = null;
          play.setAttribute("aria-pressed", "false");
          play.textContent = "Play";
          return;
        }
        play.setAttribute("aria-pressed", "true");
        play.textContent = "Pause";
        timer = setInterval(function () {
          show((Number(slider.value) + 1) % layers.errors.length);
        }, 200);
      });
    });
  }

  /* --- overview: metric select and cheapest configuration meeting a bound --- */
  function setupPareto() {
    var select = document.getElementById("metric-select");
    var bound = document.getElementById("error-bound");
    if (!select) return;
    var blocks = document.querySelectorAll(".metric-block");

    function markCheapest() {
      var text = bound ? bound.value.trim() : "";
      var limit = text === "" ? NaN : Number(text);
      var tables = document.querySelectorAll("table[data-front]");
      tables.forEach(function (table) {
        var out = table.parentNode.querySelector("[data-cheapest]");
        var best = null;
        table.querySelectorAll("tbody tr").forEach(function (row) {
          row.classList.remove("meets");
          var err = Number(row.dataset.error), ms = Number(row.dataset.ms);
          if (!isNaN(limit) && err <= limit + BOUND_SLACK) {
            if (best === null || ms < best.ms || (ms === best.ms && err < best.err)) {
              best = {row: row, ms: ms, err: err};
            }
          }
        });
        if (!out) return;
        if (isNaN(limit)) {
          out.textContent = "";
        } else if (best === null) {
          out.textContent = "No configuration has an error of at most " + fmt(limit) + ".";
        } else {
          best.row.classList.add("meets");
          out.textContent = "Cheapest with error \u2264 " + fmt(limit) + ": " +
            best.row.cells[0].textContent + " (" + best.ms.toFixed(2) + " ms).";
        }
      });
    }

    function showMetric() {
      blocks.forEach(function (block) {
        block.hidden = block.dataset.metric !== select.value;
      });
    }
    select.addEventListener("change", showMetric);
    if (bound) bound.addEventListener("input", markCheapest);
    document.getElementById("pareto-controls").addEventListener("submit", function (e) {
      e.preventDefault();
    });
    showMetric();
  }

  /* --- case page: the comparison viewer --- */
  function setupCompare(root) {
    var stage = root.querySelector("[data-stage]");
    var viewport = root.querySelector("[data-viewport]");
    var layers = {};
    root.querySelectorAll("[data-layer]").forEach(function (img) {
      layers[img.dataset.layer] = img;
    });
    var base = layers.reference;
    var buttons = root.querySelectorAll("[data-show]");
    var slider = root.querySelector("[data-slider]");
    var splitLayer = root.querySelector("[data-split-layer]");
    var splitLine = root.querySelector("[data-split-line]");
    var zoom = root.querySelector("[data-zoom]");
    var zoomValue = root.querySelector("[data-zoom-value]");
    var pixel = root.querySelector("[data-pixel]");
    var width = Number(root.dataset.width), height = Number(root.dataset.height);
    var state = {shown: "reference", split: 50, zoom: 1};
    var captions = root.querySelectorAll("[data-caption]");

    function render() {
      var splitting = state.shown === "split";
      var top = splitLayer ? splitLayer.value : "technique";
      root.classList.toggle("splitting", splitting);
      stage.dataset.shown = state.shown;
      Object.keys(layers).forEach(function (name) {
        var img = layers[name];
        var visible = splitting ? (name === "reference" || name === top) : name === state.shown;
        img.classList.toggle("visible", visible);
        img.style.clipPath = splitting && name === top && name !== "reference" ?
          "inset(0 0 0 " + state.split + "%)" : "none";
      });
      if (splitLine) splitLine.style.left = state.split + "%";
      buttons.forEach(function (b) {
        b.setAttribute("aria-pressed", String(b.dataset.show === state.shown));
      });
      // The stage is sized with the base layer: the other layers fill the stage, so at any
      // zoom and window size every layer covers exactly the base's box (a stage as wide as
      // the viewport would squash them while the base overflows it).
      base.style.width = stage.style.width = (width * state.zoom) + "px";
      base.style.height = stage.style.height = (height * state.zoom) + "px";
      captions.forEach(function (p) {
        var layer = splitting ? top : state.shown;
        p.hidden = p.dataset.caption !== (layer === "errors" ? "errors" : "visibility");
      });
      if (zoomValue) zoomValue.textContent = state.zoom + "\u00d7";
      if (slider) slider.style.width = viewport.clientWidth + "px";
    }

    function setZoom(z) {
      z = Math.max(1, Math.min(16, Math.round(z)));
      var cx = (viewport.scrollLeft + viewport.clientWidth / 2) / state.zoom;
      var cy = (viewport.scrollTop + viewport.clientHeight / 2) / state.zoom;
      state.zoom = z;
      if (zoom) zoom.value = String(z);
      render();
      viewport.scrollLeft = cx * z - viewport.clientWidth / 2;
      viewport.scrollTop = cy * z - viewport.clientHeight / 2;
    }

    buttons.forEach(function (b) {
      b.addEventListener("click", function () { state.shown = b.dataset.show; render(); });
    });
    if (slider) slider.addEventListener("input", function () {
      state.split = Number(slider.value);
      if (state.shown !== "split") state.shown = "split";
      render();
    });
    if (splitLayer) splitLayer.addEventListener("change", render);
    if (zoom) zoom.addEventListener("input", function () { setZoom(Number(zoom.value)); });

    var dragging = false;
    function splitAt(event) {
      var rect = stage.getBoundingClientRect();
      state.split = Math.max(0, Math.min(100, 100 * (event.clientX - rect.left) / rect.width));
      if (slider) slider.value = String(state.split);
      render();
    }
    stage.addEventListener("pointerdown", function (e) {
      if (state.shown !== "split") return;
      dragging = true;
      splitAt(e);
    });
    window.addEventListener("pointerup", function () { dragging = false; });
    stage.addEventListener("pointermove", function (e) {
      if (dragging) splitAt(e);
      if (pixel) {
        var rect = stage.getBoundingClientRect();
        var x = Math.floor((e.clientX - rect.left) / state.zoom);
        var y = Math.floor((e.clientY - rect.top) / state.zoom);
        if (x >= 0 && y >= 0 && x < width && y < height) pixel.textContent = "pixel x " + x + ", y " + y;
      }
    });

    document.addEventListener("keydown", function (e) {
      if (e.target && (e.target.tagName === "INPUT" || e.target.tagName === "SELECT")) return;
      var order = ["reference", "technique", "errors", "baseline"];
      var k = "1234".indexOf(e.key);
      if (k >= 0 && layers[order[k]]) { state.shown = order[k]; render(); }
      else if (e.key === "s") { state.shown = "split"; render(); }
      else if (e.key === "+" || e.key === "=") setZoom(state.zoom * 2);
      else if (e.key === "-") setZoom(state.zoom / 2);
    });
    render();
  }

  /* case page: box the worst regions' cut-outs on the shaded view (percent of the image:
     left top width height, from reports/where.py) */
  document.querySelectorAll("[data-box]").forEach(function (box) {
    var v = box.dataset.box.split(" ");
    box.style.left = v[0] + "%";
    box.style.top = v[1] + "%";
    box.style.width = v[2] + "%";
    box.style.height = v[3] + "%";
    box.classList.add("placed");
  });

  /* case page: ring this case's marker on the scene's plot (positions from the plot) */
  document.querySelectorAll("[data-ring]").forEach(function (ring) {
    ring.style.left = ring.dataset.x + "%";
    ring.style.top = ring.dataset.y + "%";
    ring.classList.add("placed");
  });

  setupPareto();
    setupFrames();
  document.querySelectorAll("[data-compare]").forEach(setupCompare);
})();
