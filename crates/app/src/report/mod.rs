//! The reports of the measuring jobs, laid out for people: the engine's jobs
//! ([`cloudscape::bench`], [`cloudscape::stability`], [`cloudscape::study`]) return data; these
//! modules turn it into Markdown, CSV and plots.

pub mod bench;
pub mod stability;
pub mod study;
