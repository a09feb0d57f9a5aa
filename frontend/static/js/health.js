// steerlab: rig health — which nodes must be online, and the alerts that follow from /api/rig/live.

export const NODES = ["sim", "controller"];

/** The services `steerlab run` supervises, from its `health/supervisor` values. */
export function supervisedServices(values) {
  return Object.keys(values || {})
    .filter((key) => key.endsWith("_running"))
    .map((key) => {
      const name = key.slice(0, -"_running".length);
      return {
        name,
        running: values[key] === true,
        restarts: values[`${name}_restarts`] ?? 0,
        exitCode: values[`${name}_last_exit_code`] ?? null,
        gaveUp: values[`${name}_gave_up`] ?? null,
      };
    });
}

/** Alerts the console works out from the live readouts (never stored, shown while true). */
export function healthAlerts(live) {
  const alerts = [];
  if (!live) return alerts;
  const health = live.health || {};
  if (!live.connected) {
    alerts.push({ level: "warning", kind: "rig_offline", message: "This server has no link to the rig (server.rig_link is off)." });
    return alerts;
  }
  const offline = NODES.filter((node) => !(health[node] && health[node].alive));
  if (offline.length) {
    alerts.push({
      level: live.active_run_id !== null && live.active_run_id !== undefined ? "critical" : "warning",
      kind: "rig_offline",
      message: `Rig ${live.rig}: ${offline.join(" and ")} node${offline.length > 1 ? "s" : ""} offline (no health report for 3 s).`,
    });
  }
  const supervisor = health.supervisor;
  if (supervisor && supervisor.alive) {
    for (const service of supervisedServices(supervisor.values)) {
      if (!service.running) {
        alerts.push({
          level: "critical",
          kind: "service_down",
          message: service.gaveUp ? `${service.name} is down: the supervisor gave up, it ${service.gaveUp}.`
            : `${service.name} stopped (exit code ${service.exitCode ?? "?"}); the supervisor is restarting it.`,
        });
      }
    }
  }
  const controller = health.controller && health.controller.values;
  const driving = live.status && live.status.state === "running";
  // between drives no states arrive and the watchdog holds the torque at zero by design; a
  // trip counts only while states flow (the first report of a drive may still be the idle one)
  if (driving && controller && controller.watchdog_active && controller.state_rate_hz > 0) {
    alerts.push({ level: "critical", kind: "watchdog", message: "Controller watchdog tripped: guidance torque is held at zero." });
  }
  if (live.guidance_alarm) {
    alerts.push({ level: "critical", kind: "guidance_lost", message: live.guidance_alarm.message });
  }
  if (controller && controller.estop) {
    alerts.push({ level: "critical", kind: "estop", message: "Emergency stop is active on the controller: press Reset rig when safe." });
  }
  const running = live.status && live.status.state === "running" && live.active_run_id !== null && live.active_run_id !== undefined;
  if (running && (live.telemetry_age_s === null || live.telemetry_age_s > 2.0)) {
    alerts.push({ level: "critical", kind: "recording_error", message: "A drive is running but no telemetry arrives: nothing is being recorded." });
  }
  if (live.status && live.status.state === "error") {
    alerts.push({ level: "critical", kind: "recording_error", message: `The rig reports an error: ${live.status.message || "no detail"}.` });
  }
  return alerts;
}

/** Thresholds of the rig's figures: [warn above, bad above]; what the rig page colours. */
export const THRESHOLDS = {
  late_steps_window: [10, 100], // of 1000 steps in the last second: 1 %, 10 %
  max_lateness_ms: [5, 20], // 20 ms late and a torque is stale
  latency_p99_ms: [2, 10],
  latency_max_ms: [10, 20],
};

/** "ok", "warn" or "bad" for a figure with a threshold; null for the others. */
export function level(name, value) {
  const limits = THRESHOLDS[name];
  if (!limits || value === null || value === undefined || Number.isNaN(Number(value))) return null;
  return value > limits[1] ? "bad" : value > limits[0] ? "warn" : "ok";
}

/** A node's rate in words: "idle" between drives rather than "0 Hz". */
export function rateText(node, values) {
  if (node === "sim") {
    if (values.trial_state !== "running") return "idle (no drive)";
    const share = values.target_rate_hz ? values.step_rate_hz / values.target_rate_hz : 1;
    return `driving at ${Math.round(values.step_rate_hz)} Hz${share < 0.95 ? " — behind schedule" : ""}`;
  }
  if (!values.state_rate_hz || values.state_rate_hz < 1) return "idle (no states to answer)";
  return `answering ${Math.round(values.state_rate_hz)} states/s`;
}
