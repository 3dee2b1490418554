// coddyac-web: decode coddyac archives (format versions 7 to 10 and 12 to 15) in node and in the browser.
export { openArchive, Archive } from './archive.js';
export { FileStore, FetchStore } from './store.js';
export { FormatError, CorruptArchiveError, IncompleteArchiveError, UnsupportedVersionError } from './errors.js';
export { DECODED_VERSIONS } from './header.js';
export { openArchiveInWorker } from './client.js';
