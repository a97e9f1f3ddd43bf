//! The run's shared token as both sides read it: a file whose contents, without surrounding whitespace, are
//! the secret a worker quotes in `RegisterRequest.token`.

use std::path::Path;

/// Why a token file cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum TokenFileError {
    /// The file could not be read.
    #[error("reading token file {path}: {error}")]
    Read {
        /// The file.
        path: String,
        /// The I/O error.
        error: std::io::Error,
    },
    /// The file holds only whitespace.
    #[error("token file {path} is empty")]
    Empty {
        /// The file.
        path: String,
    },
}

/// Reads a token file: its contents without surrounding whitespace, which must not be empty.
pub fn read_token_file(path: &Path) -> Result<String, TokenFileError> {
    let raw = std::fs::read_to_string(path).map_err(|error| TokenFileError::Read {
        path: path.display().to_string(),
        error,
    })?;
    let token = raw.trim().to_string();
    if token.is_empty() {
        return Err(TokenFileError::Empty {
            path: path.display().to_string(),
        });
    }
    Ok(token)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_token_file_is_trimmed_and_must_not_be_empty() {
        let dir = std::env::temp_dir().join(format!("gprl-token-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let good = dir.join("good");
        std::fs::write(&good, "  s3cret\n").unwrap();
        assert_eq!(read_token_file(&good).unwrap(), "s3cret");
        let empty = dir.join("empty");
        std::fs::write(&empty, " \n").unwrap();
        assert!(read_token_file(&empty).unwrap_err().to_string().ends_with("is empty"));
        let missing = read_token_file(&dir.join("missing")).unwrap_err().to_string();
        assert!(missing.starts_with("reading token file "), "{missing}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
