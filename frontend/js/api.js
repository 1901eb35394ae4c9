// REST calls to the ground station: JSON in and out, the session cookie sent, errors with the server's text.

export class ApiError extends Error {
  constructor(status, body) {
    super(body?.message ?? body?.detail ?? `HTTP ${status}`);
    this.status = status;
    this.body = body;
  }
}

/** Returns {status, body} for any HTTP answer (the caller decides what a 422 means). */
export async function request(path, { method = "GET", body } = {}) {
  const response = await fetch(path, {
    method,
    credentials: "same-origin",
    headers: body === undefined ? {} : { "content-type": "application/json" },
    body: body === undefined ? undefined : JSON.stringify(body),
  });
  let parsed = null;
  const type = response.headers.get("content-type") ?? "";
  if (type.includes("json")) parsed = await response.json();
  else if (response.status !== 204) parsed = { message: await response.text() };
  return { status: response.status, body: parsed };
}

/** Like request(), but a non-2xx answer throws ApiError. */
export async function api(path, options) {
  const { status, body } = await request(path, options);
  if (status < 200 || status >= 300) throw new ApiError(status, body);
  return body;
}
