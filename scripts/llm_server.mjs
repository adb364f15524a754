// An OpenAI-compatible chat-completions server with tool calling over llama.cpp, for the
// agent's real-server integration test (tests/agent/test_real_llm_server.py).
//
// Why this and not llama.cpp's own `llama-server`: no registry package reachable here ships that
// executable. The npm package node-llama-cpp ships llama.cpp prebuilt (libllama, libggml and a
// Node addon), so this file serves `POST /v1/chat/completions` with it: OpenAI `messages` (system,
// user, assistant with `tool_calls`, `tool` results) become node-llama-cpp's chat history, the
// request's `tools` become its functions (their calls are grammar-constrained JSON, as llama.cpp's
// server does with --jinja), and the model's function calls come back as `message.tool_calls`.
// `GET /v1/models` and `GET /health` answer too. Start it with scripts/llm_server.sh.
//
// Usage: node scripts/llm_server.mjs --model FILE.gguf [--host 127.0.0.1] [--port 8080]
//        [--threads 2] [--ctx 4096] [--max-tokens 256]

import http from "node:http";
import path from "node:path";
import {pathToFileURL} from "node:url";

// node-llama-cpp lives in a cache folder (scripts/llm_server.sh installs it), not in this repo
const modules = process.env.SKILLWEAVE_NODE_MODULES || path.join(process.cwd(), "node_modules");
const {getLlama, LlamaChat} = await import(
    pathToFileURL(path.join(modules, "node-llama-cpp", "dist", "index.js")).href);

function arg(name, fallback) {
    const i = process.argv.indexOf(`--${name}`);
    return i >= 0 && i + 1 < process.argv.length ? process.argv[i + 1] : fallback;
}

const modelPath = arg("model", process.env.SKILLWEAVE_LLM_GGUF);
const host = arg("host", "127.0.0.1");
const port = Number(arg("port", "8080"));
const threads = Number(arg("threads", "2"));
const contextSize = Number(arg("ctx", "4096"));
const maxTokensDefault = Number(arg("max-tokens", "256"));
if (!modelPath) {
    console.error("llm_server: give --model FILE.gguf (or SKILLWEAVE_LLM_GGUF)");
    process.exit(2);
}

// A JSON schema as node-llama-cpp's grammar takes it: only the keywords it knows survive.
function grammarSchema(s) {
    if (!s || typeof s !== "object") return {type: "string"};
    if (Array.isArray(s.enum)) return {enum: s.enum};
    if (s.const !== undefined) return {const: s.const};
    const out = {};
    if (s.description) out.description = String(s.description);
    switch (s.type) {
        case "object": {
            out.type = "object";
            const props = s.properties || {};
            if (Object.keys(props).length) {
                out.properties = Object.fromEntries(
                    Object.entries(props).map(([k, v]) => [k, grammarSchema(v)]));
            }
            if (s.additionalProperties && typeof s.additionalProperties === "object") {
                out.additionalProperties = grammarSchema(s.additionalProperties);
            } else if (!out.properties) {
                out.properties = {};
            }
            return out;
        }
        case "array":
            return {...out, type: "array", items: grammarSchema(s.items)};
        case "integer":
        case "number":
        case "boolean":
        case "null":
            return {...out, type: s.type};
        default:
            return {...out, type: "string"};
    }
}

function functionsOf(tools) {
    const fns = {};
    for (const t of tools || []) {
        const f = t && t.function;
        if (!f || !f.name) continue;
        fns[f.name] = {description: f.description || "", params: grammarSchema(f.parameters || {type: "object"})};
    }
    return fns;
}

function textOf(content) {
    if (typeof content === "string") return content;
    if (Array.isArray(content)) {  // content parts: the text ones (no image input in this server)
        return content.filter((p) => p && p.type === "text").map((p) => p.text).join("\n");
    }
    return content == null ? "" : String(content);
}

// OpenAI messages -> node-llama-cpp chat history (tool results go into their function call).
function historyOf(messages) {
    const history = [];
    const byId = new Map();
    for (const m of messages) {
        if (m.role === "system") history.push({type: "system", text: textOf(m.content)});
        else if (m.role === "user") history.push({type: "user", text: textOf(m.content)});
        else if (m.role === "assistant") {
            const response = [];
            const text = textOf(m.content);
            if (text) response.push(text);
            for (const [i, tc] of (m.tool_calls || []).entries()) {
                let params = tc.function && tc.function.arguments;
                try { params = typeof params === "string" ? JSON.parse(params) : params; } catch { /* keep text */ }
                const call = {type: "functionCall", name: tc.function.name, params, result: "", startsNewChunk: i === 0};
                byId.set(tc.id, call);
                response.push(call);
            }
            history.push({type: "model", response});
        } else if (m.role === "tool") {
            const call = byId.get(m.tool_call_id);
            if (call) call.result = textOf(m.content);
            else history.push({type: "user", text: `(tool result) ${textOf(m.content)}`});
        } else {
            throw Object.assign(new Error(`unknown message role ${JSON.stringify(m.role)}`), {status: 400});
        }
    }
    history.push({type: "model", response: []});  // the answer to generate
    return history;
}

const llama = await getLlama({gpu: false, build: "never"});
const model = await llama.loadModel({modelPath});
const context = await model.createContext({contextSize, threads});
const modelName = modelPath.split("/").pop();
let busy = Promise.resolve();  // one sequence: requests are answered one after another

async function complete(body) {
    if (!Array.isArray(body.messages) || body.messages.length === 0) {
        throw Object.assign(new Error("'messages' must be a non-empty list"), {status: 400});
    }
    const functions = functionsOf(body.tools);
    const useTools = Object.keys(functions).length > 0 && body.tool_choice !== "none";
    const sequence = context.getSequence();
    try {
        const chat = new LlamaChat({contextSequence: sequence});
        const res = await chat.generateResponse(historyOf(body.messages), {
            functions: useTools ? functions : undefined,
            documentFunctionParams: true,
            maxTokens: Number(body.max_tokens || maxTokensDefault),
            temperature: Number(body.temperature ?? 0),
            maxParallelFunctionCalls: 4,
        });
        const calls = (res.functionCalls || []).map((fc, i) => ({
            id: `call_${Date.now().toString(36)}_${i}`,
            type: "function",
            function: {name: fc.functionName, arguments: JSON.stringify(fc.params ?? {})},
        }));
        const message = {role: "assistant", content: res.response || (calls.length ? null : "")};
        if (calls.length) message.tool_calls = calls;
        return {
            id: `chatcmpl-${Date.now().toString(36)}`,
            object: "chat.completion",
            created: Math.floor(Date.now() / 1000),
            model: body.model || modelName,
            choices: [{index: 0, message, finish_reason: calls.length ? "tool_calls" : "stop"}],
        };
    } finally {
        sequence.dispose();
    }
}

function send(res, status, obj) {
    const data = JSON.stringify(obj);
    res.writeHead(status, {"Content-Type": "application/json", "Content-Length": Buffer.byteLength(data)});
    res.end(data);
}

const server = http.createServer((req, res) => {
    const route = (req.url || "").split("?")[0];
    if (req.method === "GET" && (route === "/health" || route === "/v1/health")) return send(res, 200, {status: "ok"});
    if (req.method === "GET" && route === "/v1/models") {
        return send(res, 200, {object: "list", data: [{id: modelName, object: "model", owned_by: "local"}]});
    }
    if (req.method !== "POST" || route !== "/v1/chat/completions") {
        return send(res, 404, {error: {message: `no route ${req.method} ${route}`, type: "not_found"}});
    }
    let raw = "";
    req.on("data", (c) => { raw += c; });
    req.on("end", () => {
        let body;
        try { body = JSON.parse(raw); } catch (e) {
            return send(res, 400, {error: {message: `the body is not JSON: ${e.message}`, type: "invalid_request_error"}});
        }
        busy = busy.then(() => complete(body)).then(
            (out) => send(res, 200, out),
            (e) => send(res, e.status || 500, {error: {message: String(e.message || e), type: "server_error"}}),
        );
    });
});
server.listen(port, host, () => {
    console.log(`llm_server: ${modelName} on http://${host}:${port}/v1 (threads ${threads}, context ${contextSize})`);
});
for (const sig of ["SIGINT", "SIGTERM"]) process.on(sig, () => { server.close(); process.exit(0); });
