//! `gprl credential`: issue a worker's credential, its identity when the coordinator verifies results
//! (`--verify-fraction`, docs/protocol.md).

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::Args;

use super::evaluator::create_secret_file;
use crate::console::{errln, outln};
use crate::service::identity::CredentialKey;

/// `gprl credential`.
#[derive(Debug, Args)]
pub struct CredentialArgs {
    /// The worker's identity (1 to 64 letters, digits, '.', '_' or '-'), named in the coordinator's log.
    pub name: String,
    /// The coordinator's credential key (`gprl train --credential-key FILE`); created, readable by its owner
    /// only, when it does not exist.
    #[arg(long, value_name = "FILE")]
    pub key: PathBuf,
    /// Make the worker a trusted referee: its result alone settles a replicated episode. Only for a machine as
    /// trustworthy as the coordinator's own.
    #[arg(long)]
    pub trusted: bool,
}

/// Prints worker `name`'s credential under the key in `--key`, creating the key first when the file does not
/// exist.
pub fn run(a: CredentialArgs) -> Result<ExitCode> {
    let key = if a.key.exists() {
        gprl_proto::token::read_token_file(&a.key).context("--key")?
    } else {
        let key = create_secret_file(&a.key, "the credential key")?;
        errln!(
            "created the credential key {} (give it to the coordinator as --credential-key; keep it secret)",
            a.key.display()
        );
        key
    };
    let credential = CredentialKey::new(key.into_bytes()).issue(&a.name, a.trusted)?;
    outln!("{credential}");
    errln!("save this line in a file on the worker's machine and start it with gprl-worker --credential-file FILE");
    Ok(ExitCode::SUCCESS)
}
