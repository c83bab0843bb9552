// The page's own record of script errors, started before anything else runs: tests and users read
// window.mvhrErrors, and the status line at the canvas's foot shows the first one.
window.mvhrErrors = [];
(function () {
  function record(message) {
    window.mvhrErrors.push(message);
    var status = document.getElementById("status");
    if (status && window.mvhrErrors.length === 1) {
      status.textContent = "error: " + message;
      status.className = "error";
    }
  }
  window.addEventListener("error", function (e) { record(String(e.message || e)); });
  window.addEventListener("unhandledrejection", function (e) { record("unhandled rejection: " + String(e.reason)); });
  var original = console.error;
  console.error = function () {
    record(Array.prototype.join.call(arguments, " "));
    original.apply(console, arguments);
  };
})();
