//! Running the `nestdex` binary from the integration tests.

#![allow(dead_code)] // each test binary uses the helpers it needs

use std::process::Command;

/// Runs `nestdex ARGS`: (exit status, standard output, standard error).
pub fn run(args: &[&str]) -> (i32, String, String) {
    run_env(args, &[])
}

/// Runs `nestdex ARGS` with these environment variables set.
pub fn run_env(args: &[&str], env: &[(&str, &str)]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_nestdex"))
        .args(args)
        .envs(env.iter().copied())
        .output()
        .expect("run nestdex");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// Runs `nestdex ARGS`: (exit status, standard output parsed as one JSON value or `Null`,
/// standard error).
pub fn run_json(args: &[&str]) -> (i32, serde_json::Value, String) {
    run_json_env(args, &[])
}

/// [`run_json`] with these environment variables set.
pub fn run_json_env(args: &[&str], env: &[(&str, &str)]) -> (i32, serde_json::Value, String) {
    let (code, stdout, stderr) = run_env(args, env);
    let v = serde_json::from_str(stdout.trim()).unwrap_or(serde_json::Value::Null);
    (code, v, stderr)
}

/// A one-thread HTTP server answering every request with the chat-completions body of an
/// OpenAI-compatible server (vLLM's shape) whose message is `answer`; returns its address and
/// the request bodies it saw. Stops after `max` requests or 30 s.
pub fn chat_server(
    answer: &'static str,
    max: usize,
) -> (
    std::net::SocketAddr,
    std::sync::Arc<std::sync::Mutex<Vec<String>>>,
) {
    use std::io::{BufRead, BufReader, Read, Write};
    let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = listener.local_addr().unwrap();
    let seen = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
    let log = std::sync::Arc::clone(&seen);
    std::thread::spawn(move || {
        for stream in listener.incoming().take(max) {
            let Ok(mut stream) = stream else { return };
            let _ = stream.set_read_timeout(Some(std::time::Duration::from_secs(30)));
            let mut reader = BufReader::new(stream.try_clone().unwrap());
            let mut length = 0usize;
            loop {
                let mut line = String::new();
                if reader.read_line(&mut line).unwrap_or(0) == 0 || line == "\r\n" {
                    break;
                }
                if let Some(v) = line.to_ascii_lowercase().strip_prefix("content-length:") {
                    length = v.trim().parse().unwrap_or(0);
                }
            }
            let mut body = vec![0u8; length];
            let _ = reader.read_exact(&mut body);
            log.lock()
                .unwrap()
                .push(String::from_utf8_lossy(&body).into_owned());
            let reply = serde_json::json!({
                "id": "chatcmpl-1", "object": "chat.completion", "created": 0, "model": "test-vlm",
                "choices": [{ "index": 0, "finish_reason": "stop",
                              "message": { "role": "assistant", "content": answer } }],
            })
            .to_string();
            let _ = write!(
                stream,
                "HTTP/1.1 200 OK\r\nContent-Type: application/json\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{reply}",
                reply.len()
            );
        }
    });
    (addr, seen)
}
