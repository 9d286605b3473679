/* The page's state: what is shown and followed. One object, read and changed by the parts of the page. */

export const state = {
  maps: [],
  mapId: null,
  planInputs: new Map(), // map id -> {goal: [x, y] | null, starts: [[x, y]...], plan, compare}: plan state per map
  plan: null, // PlanRead of the map shown
  compare: null,
  routeShown: 0,
  picking: null, // "goal" | "start" while the next click in the 3-D view sets it
  mission: null, // MissionRead
  missionRoute: null, // the route dict the mission executes
  missionPlan: null, // the plan it comes from (goal, fence)
  missionRouteLoaded: Promise.resolve(), // settles once missionRoute is known for the mission followed
  stream: null,
  streamWanted: false,
  lastStreamAt: 0, // performance.now() of the stream's last message (heartbeats included)
  commands: [], // {label, mode, status, planned_team_wh}
  terrain: null, // {mapId, origin, resolution, rows, cols, elevation: Float32Array}: the followed mission's ground
  modules: new Map(), // name -> latest ModuleTelemetry dict
  power: new Map(), // name -> {t_s, wh, w}: draw estimated from successive telemetry (W)
  lastTelemetryAt: null, // performance.now() of the last frame
  serverAwaiting: null, // id of the followed mission while the server says it waits for an operator
  awaitingReason: null,
  docking: [],
  lastModuleRender: 0,
  linkLost: new Set(),
  selectedAnalysis: null,
  replaying: false, // a finished mission's replay owns the top bar's live fields
  reasonFor: null, // the take-over this page made without a reason yet: its reason may follow
  reasonSent: "",
  pending: new Map(), // operator command -> its Idempotency-Key, while it waits for the server's answer
};
