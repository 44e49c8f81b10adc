// The service's public REST API, as every other client uses it (see docs/service.md).
// The API key lives in sessionStorage only: it is gone when the tab closes, and it is sent as
// X-API-Key on every call (artifact downloads too, which is why they go through fetch + blob
// instead of a plain link: a link cannot carry the header).

const KEY_NAME = "c2r3d.apiKey";

export function getKey() {
  return sessionStorage.getItem(KEY_NAME) || "";
}

export function setKey(key) {
  if (key) sessionStorage.setItem(KEY_NAME, key);
  else sessionStorage.removeItem(KEY_NAME);
}

/** An API error with the service's stable shape {error: {code, message, details}}. */
export class ApiError extends Error {
  constructor(status, code, message, details) {
    super(message);
    this.status = status;
    this.code = code;
    this.details = details || {};
  }

  /** One line for the page: "415 unrecognised_format: not a point-cloud ..." */
  describe() {
    return `${this.status || "network"} ${this.code}: ${this.message}`;
  }
}

async function request(path, options = {}) {
  const headers = new Headers(options.headers || {});
  const key = getKey();
  if (key) headers.set("X-API-Key", key);
  let response;
  try {
    response = await fetch(path, { ...options, headers });
  } catch (err) {
    throw new ApiError(0, "network_error", `the service did not answer (${err.message})`);
  }
  if (!response.ok) {
    let body = null;
    try {
      body = await response.json();
    } catch {
      // Starlette answers a few errors (416) as plain text; keep the status then
    }
    const e = body && body.error;
    throw new ApiError(
      response.status,
      e ? e.code : "http_error",
      e ? e.message : `${response.status} ${response.statusText}`,
      e ? e.details : {},
    );
  }
  return response;
}

export async function getJson(path) {
  return (await request(path)).json();
}

/** The methods and the one a request without a method runs: {data, default}. */
export async function listMethods() {
  return await getJson("/methods");
}

export async function listJobs(limit = 50) {
  return (await getJson(`/jobs?limit=${limit}`)).data;
}

export async function getJob(id) {
  return getJson(`/jobs/${encodeURIComponent(id)}`);
}

export async function cancelJob(id) {
  return (await request(`/jobs/${encodeURIComponent(id)}/cancel`, { method: "POST" })).json();
}

/** POST /reconstruct (one file) or POST /batches (several): resolves to a list of jobs. */
export async function submit(files, options) {
  const form = new FormData();
  for (const [name, value] of Object.entries(options)) form.append(name, String(value));
  if (files.length === 1) {
    form.append("file", files[0], files[0].name);
    const r = await request("/reconstruct", { method: "POST", body: form });
    return [await r.json()];
  }
  for (const f of files) form.append("files", f, f.name);
  const r = await request("/batches", { method: "POST", body: form });
  return (await r.json()).jobs;
}

/** An artifact's bytes (the job's `artifacts[].url`). */
export async function fetchArtifact(url) {
  return (await request(url)).arrayBuffer();
}

/** Save an artifact as a file: fetch with the key, then click a blob: link. */
export async function downloadArtifact(url, filename) {
  const blob = await (await request(url)).blob();
  const href = URL.createObjectURL(blob);
  const a = document.createElement("a");
  a.href = href;
  a.download = filename;
  document.body.appendChild(a);
  a.click();
  a.remove();
  setTimeout(() => URL.revokeObjectURL(href), 10_000);
}
