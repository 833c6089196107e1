//! Cancellation of waiting calls: waves of Estimate calls, more than the
//! model queue holds, each given up (RST_STREAM CANCEL) 150 ms after it
//! was sent, over and over until the attack ends. The server must drop
//! what was cancelled instead of running it (counted as
//! `plpp_dropped_total{reason="cancelled"}`), and empty its queue.

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use super::{Ctx, Notes, Outcome};
use plpp::api::proto as pb;

/// Calls per wave (the default model queue holds 32).
const WAVE: usize = 48;

pub(crate) async fn run(ctx: &Ctx) -> Outcome {
    let mut notes = Notes::new();
    let ch = match tonic::transport::Endpoint::from_shared(format!("http://{}", ctx.grpc)) {
        Ok(e) => match e.connect().await {
            Ok(ch) => ch,
            Err(e) => return Outcome::failed(notes, format!("connect: {e}")),
        },
        Err(e) => return Outcome::failed(notes, e.to_string()),
    };
    let client = pb::plpp_client::PlppClient::new(ch)
        .max_decoding_message_size(64 << 20)
        .max_encoding_message_size(64 << 20);
    let mut answers: BTreeMap<String, usize> = BTreeMap::new();
    let mut waves = 0usize;
    while Instant::now() < ctx.until {
        let mut calls = Vec::new();
        for _ in 0..WAVE {
            let mut c = client.clone();
            let req = ctx.normal.clone();
            calls.push(tokio::spawn(async move {
                let call = c.estimate(tonic::Request::new((*req).clone()));
                match tokio::time::timeout(Duration::from_millis(150), call).await {
                    Ok(Ok(_)) => "OK".to_string(),
                    Ok(Err(s)) => format!("{:?}", s.code()),
                    Err(_) => "cancelled by the client".to_string(),
                }
            }));
        }
        for c in calls {
            if let Ok(a) = c.await {
                *answers.entry(a).or_insert(0) += 1;
            }
        }
        waves += 1;
    }
    // What the server made of it, once the last wave has settled.
    let mut queue = None;
    let mut dropped = None;
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(5) {
        if let Ok((200, text)) =
            super::honest::http_text(ctx.http, "/metrics", Duration::from_secs(2)).await
        {
            queue = super::metric(&text, "plpp_queue_depth");
            dropped = super::metric(&text, r#"plpp_dropped_total{reason="cancelled"}"#);
            if queue == Some(0.0) {
                break;
            }
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    notes.insert("waves".into(), waves.into());
    notes.insert(
        "answers".into(),
        serde_json::to_value(&answers).unwrap_or_default(),
    );
    notes.insert(
        "queue depth after".into(),
        serde_json::to_value(queue).unwrap_or_default(),
    );
    notes.insert(
        "dropped as cancelled (server)".into(),
        serde_json::to_value(dropped).unwrap_or_default(),
    );
    // Calls cancelled while they decode never reach the queue, so the
    // count of those dropped from it is reported, not required.
    let expected = match queue {
        Some(0.0) => Ok(()),
        _ => Err(format!(
            "the model queue should be empty after the attack (is {queue:?})"
        )),
    };
    Outcome::expecting(notes, expected)
}
