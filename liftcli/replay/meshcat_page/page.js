function liftcliStart(feed) {
  var cfg = LIFTCLI_VIEW;
  var pane = document.getElementById("meshcat-pane");
  function webgl() {
    try {
      var c = document.createElement("canvas");
      return !!(window.WebGLRenderingContext && (c.getContext("webgl2") || c.getContext("webgl")));
    } catch (e) { return false; }
  }
  function refuse(why) {
    if (why) console.warn("liftcli: no WebGL:", why);
    pane.style.display = "none";
    document.getElementById("liftcli-bar").style.display = "none";
    document.getElementById("liftcli-title").style.display = "none";
    document.getElementById("liftcli-legend").style.display = "none";
    document.getElementById("liftcli-phase").style.display = "none";
    document.getElementById("liftcli-nowebgl").style.display = "block";
    return null;
  }
  if (!webgl()) return refuse();
  var viewer;
  try { viewer = new MeshCat.Viewer(pane); } catch (e) { return refuse(e); }
  window.viewer = viewer;
  feed(viewer);
  liftcliSideView(viewer, cfg, pane);
  viewer.set_property(["Axes"], "visible", false);
  liftcliBar(viewer, cfg);
  return viewer;
}
function liftcliSideView(viewer, cfg, pane) {
  // meshcat turns three.js's y-up world to z-up and its camera back (the "rotated" node), and
  // liftcli turns the robot frame's y-up onto meshcat's z: in the camera's own frame the robot
  // frame is three.js's. A camera on +z, looking along -z, y up, sees the sagittal x-y plane
  // flat, the robot on the left and the person on the right.
  var cx = 0.5 * (cfg.x0 + cfg.x1), cy = 0.5 * (cfg.y0 + cfg.y1);
  var hw = 0.55 * (cfg.x1 - cfg.x0) + 0.1, hh = 0.55 * (cfg.y1 - cfg.y0) + 0.15;
  var cam = viewer.camera, fov = 30, tan = Math.tan(fov * Math.PI / 360);
  var aspect = Math.max(pane.clientWidth, 1) / Math.max(pane.clientHeight, 1);
  var dist = Math.max(hh / tan, hw / (tan * aspect));
  var ty = cy - 0.06 * hh;  // a little room under the figure for the time bar
  cam.fov = fov; cam.near = dist / 50; cam.far = dist * 20;
  cam.position.set(cx, ty, dist);
  viewer.controls.target.set(cx, ty, 0);
  viewer.controls.update();
  viewer.set_3d_pane_size();
}
function liftcliMap(points, from, to, x) {
  // piecewise linear through points[i][from] -> points[i][to] (both increasing)
  var n = points.length;
  if (x <= points[0][from]) return points[0][to] + (x - points[0][from]);
  for (var i = 1; i < n; i++) {
    var p = points[i - 1], q = points[i];
    if (x <= q[from]) {
      var w = q[from] - p[from];
      return w > 0 ? p[to] + (x - p[from]) * (q[to] - p[to]) / w : q[to];
    }
  }
  return points[n - 1][to] + (x - points[n - 1][from]);
}
function liftcliAt(list, t) {
  // the last entry whose time (its [0]) is at or before t
  var found = null;
  for (var i = 0; i < list.length && list[i][0] <= t + 1e-9; i++) found = list[i];
  return found;
}
function liftcliPhase(cfg, t, frame) {
  var caption = liftcliAt(cfg.captions, t);
  var span = null;
  for (var i = 0; i < cfg.spans.length; i++) {
    var s = cfg.spans[i];
    if (t >= s.t0_s - 1e-9 && t <= s.t1_s + 1e-9) span = s;
  }
  var head = "";
  if (span) {
    head = span.name + " " + (t - span.t0_s).toFixed(2) + " s";
    head += span.took_s !== null ? " of " + span.took_s.toFixed(2) + " s" : "";
    var f = cfg.chest_n[Math.max(0, Math.min(cfg.chest_n.length - 1, frame))];
    if (f !== null) head += ": chest " + f + " N";
    head += " ·";
  }
  document.getElementById("liftcli-span").textContent = head;
  document.getElementById("liftcli-caption").textContent = caption ? caption[1] : "";
}
function liftcliBar(viewer, cfg) {
  var anim = viewer.animator;
  var play = document.getElementById("liftcli-play");
  var slider = document.getElementById("liftcli-time");
  var clock = document.getElementById("liftcli-clock");
  slider.max = String(cfg.play_s);
  var toPlay = function (t) { return liftcliMap(cfg.clock, 1, 0, t); };
  var toSession = function (a) { return liftcliMap(cfg.clock, 0, 1, a); };
  document.getElementById("liftcli-spans").innerHTML = cfg.spans.map(function (s) {
    var a = toPlay(s.t0_s), b = toPlay(s.t1_s), w = Math.max(cfg.play_s, 1e-9);
    return '<span title="' + s.label + '" style="left:' + (100 * a / w).toFixed(2) +
      '%;width:' + (100 * Math.max(b - a, 0) / w).toFixed(2) + '%"></span>';
  }).join("");
  var m = /[#&]t=([-+0-9.eE]+)/.exec(window.location.hash);
  var pending = m ? toPlay(Number(m[1])) : null;
  function seek(t) {
    anim.pause();
    anim.seek(t);
    anim.display_progress(t);
  }
  play.onclick = function () {
    if (anim.playing) { anim.pause(); return; }
    if (anim.time >= anim.duration - 1e-6) anim.reset();
    anim.play();
  };
  slider.oninput = function () { seek(Number(slider.value)); };
  function show() {
    if (pending !== null && anim.duration > 0) {
      seek(Math.max(0, Math.min(anim.duration, pending)));
      pending = null;
    }
    if (document.activeElement !== slider) slider.value = String(anim.time);
    var t = toSession(anim.time);
    clock.textContent = "t = " + t.toFixed(2) + " s";
    liftcliPhase(cfg, t, Math.round(anim.time * cfg.fps));
    play.textContent = anim.playing ? "pause" : "play";
  }
  show();
  (function tick() { show(); requestAnimationFrame(tick); })();
}
