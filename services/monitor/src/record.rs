//! Recording to MCAP with JSON-encoded channels (Foxglove opens it), one
//! channel per service, log time = wall-clock receive time.

use mcap::records::MessageHeader;
use serde::Serialize;
use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;
use std::time::{SystemTime, UNIX_EPOCH};

pub struct Recorder {
    writer: mcap::Writer<BufWriter<File>>,
    channels: HashMap<String, u16>,
    sequence: u32,
    count: u64,
}

impl Recorder {
    pub fn create(path: &Path) -> Result<Recorder, String> {
        let file = File::create(path).map_err(|e| format!("{}: {e}", path.display()))?;
        let writer = mcap::WriteOptions::new()
            .compression(None)
            .profile("")
            .create(BufWriter::new(file))
            .map_err(|e| format!("{}: {e}", path.display()))?;
        Ok(Recorder {
            writer,
            channels: HashMap::new(),
            sequence: 0,
            count: 0,
        })
    }

    /// One sample on `topic` (a service name), as JSON.
    pub fn write<T: Serialize>(&mut self, topic: &str, sample: &T) -> Result<(), String> {
        let channel_id = match self.channels.get(topic) {
            Some(&id) => id,
            None => {
                let id = self
                    .writer
                    .add_channel(0, topic, "json", &BTreeMap::new())
                    .map_err(|e| e.to_string())?;
                self.channels.insert(topic.to_string(), id);
                id
            }
        };
        let data = serde_json::to_vec(sample).map_err(|e| e.to_string())?;
        let now_ns = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos() as u64);
        self.sequence = self.sequence.wrapping_add(1);
        let header = MessageHeader {
            channel_id,
            sequence: self.sequence,
            log_time: now_ns,
            publish_time: now_ns,
        };
        self.writer
            .write_to_known_channel(&header, &data)
            .map_err(|e| e.to_string())?;
        self.count += 1;
        Ok(())
    }

    pub fn finish(mut self) -> Result<u64, String> {
        self.writer.finish().map_err(|e| e.to_string())?;
        Ok(self.count)
    }
}
