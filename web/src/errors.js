// Errors of the archive reader, named as the Python package names them (docs/FORMAT.md section 8).

/** Anything wrong with an archive: its bytes, its parts or its version. */
export class FormatError extends Error {
  constructor(message) {
    super(message);
    this.name = 'FormatError';
  }
}

/** Bytes that fail a checksum or do not decode. */
export class CorruptArchiveError extends FormatError {
  constructor(message) {
    super(message);
    this.name = 'CorruptArchiveError';
  }
}

/** A missing array or chunk. */
export class IncompleteArchiveError extends FormatError {
  constructor(message) {
    super(message);
    this.name = 'IncompleteArchiveError';
  }
}

/** A format version this reader does not decode. */
export class UnsupportedVersionError extends FormatError {
  constructor(message) {
    super(message);
    this.name = 'UnsupportedVersionError';
  }
}

/** Prefix the message of a FormatError with where it happened (other errors pass through). */
export function within(where, fn) {
  try {
    return fn();
  } catch (err) {
    if (err instanceof FormatError && !err.message.startsWith(where)) {
      err.message = `${where}: ${err.message}`;
    }
    throw err;
  }
}
